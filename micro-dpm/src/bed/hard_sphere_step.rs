//! Hard spheres in a walled box, moved through one flow step by processing
//! their collisions in time order [docs/model.md §2.3, §2.5].
//!
//! Each flow step starts with every particle at the step's start time
//! (velocities already kicked by the step's forces); particles then move on
//! straight lines, and the binary collisions (pair and wall) inside the
//! step are taken from a priority queue. Every particle keeps its own time
//! (lazy motion) and a collision counter that marks stale events. Pairs
//! come from a Verlet neighbour list (all pairs closer than R_a + R_b +
//! skin, the skin fit to the speed most particles stay below). A particle
//! that may have moved half a skin since the build has outrun its list: for
//! the step, its partners come from a cell search instead (a bubbling bed
//! always has a few fast particles, which would otherwise force a rebuild
//! every step); the list is rebuilt when more than one particle in
//! [`OUTRUN_SHARE`] has outrun it. Within a step only events before its
//! end are queued, so most particles queue nothing.
//!
//! Aggregation [T6.1]: the caller decides per collision whether it tries to
//! merge; a merge happens only if the merged sphere (volume V_a + V_b, at
//! the mass centre) overlaps no other sphere and no wall, else the pair
//! rebounds and the refusal is reported. The merged particle keeps mass,
//! volume and momentum; its spin keeps the pair's spin angular momentum
//! Σ I ω (the orbital part about the mass centre is lost with the
//! rebound that does not happen). The other particle leaves the box.
//!
//! Inelastic collapse: a particle that collides more than a set number of
//! times within one flow step stops the step with an error that names it;
//! three remedies can be switched on: freezing (a particle past a number
//! of collisions in one step stops and is a wall to the others until the
//! step ends: jammed, enduring contacts at rest), `elastic_below_m_s` (restitution 1
//! below a small normal impact speed) and the TC model of Luding &
//! McNamara (restitution 1 for a particle that collided less than t_c ago).

use std::time::Instant;

use rayon::prelude::*;

use crate::bed::event_queue::{Event, EventQueue};
use crate::bed::neighbours::{CellGrid, NeighbourList, largest_live_radius};
use crate::bed::particle::Kin;
use crate::bed::phase_times::PhaseTimes;
use crate::collision::{Contact, Sphere, Vec3, collide, collide_wall};

const WALL: u32 = u32::MAX - 8;
/// No partner (above the wall codes).
const NO_PARTNER: u32 = u32::MAX;

/// The list is rebuilt when more than one live particle in this many has
/// outrun it.
const OUTRUN_SHARE: usize = 50;

/// A sphere whose partners are being looked for: its position at the time
/// of the search, velocity and radius.
struct Mover {
    x: Vec3,
    v: Vec3,
    radius: f64,
}

/// What became of one particle–particle collision.
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    Rebound,
    Merged,
    /// Drawn to merge, rebounded for lack of room.
    Refused,
}

/// One particle–particle collision of a step, by class (before a merge).
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone, Copy, PartialEq)]
pub struct CollisionRecord {
    /// Time within the step, s.
    pub t_s: f64,
    pub class_a: u32,
    pub class_b: u32,
    pub outcome: Outcome,
}

/// A step stopped by a pile-up of collisions.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "inelastic collapse: particle {particle} (class {class}, at x = {x:.4} m, y = {y:.4} m, z = {z:.4} m) collided {collisions} times within one flow step (limit `bed.max_collisions_per_particle_step`); switch on the TC model `contact.tc_s` (e.g. 1e-5) or `contact.elastic_below_m_s` (e.g. 0.01)"
)]
pub struct Collapse {
    pub particle: usize,
    pub class: u32,
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub collisions: u32,
}

/// One sphere to put in the box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    pub x: Vec3,
    pub v: Vec3,
    pub radius: f64,
    pub mass: f64,
    pub class: u32,
}

/// The spheres of a bed and their collision machinery.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct HardSpheres {
    /// Box size (x width, y depth, z height), m; walls at 0 and at the size.
    pub size: Vec3,
    pub contact: Contact,
    /// Normal impact speed below which collisions are elastic, m/s.
    pub elastic_below_m_s: f64,
    /// TC model (Luding & McNamara 1998): a collision of a particle that
    /// collided less than this long ago is elastic, s (0: off).
    /// Walls reflect specularly (e = 1, no friction) instead of taking
    /// the particle–particle parameters.
    pub elastic_walls: bool,
    pub tc_s: f64,
    last_hit: Vec<f64>,
    clock: f64,
    /// Freeze remedy: a particle that collides more than this many times
    /// within one flow step stops and is immovable (a wall to the others)
    /// for the rest of the step (0: off).
    pub freeze_after: u32,
    frozen: Vec<bool>,
    /// Particles frozen so far.
    pub freezes: u64,
    pub max_collisions_per_step: u32,
    /// Position, velocity, local time and radius, one cache line each.
    pub kin: Vec<Kin>,
    pub omega: Vec<Vec3>,
    pub mass: Vec<f64>,
    pub class: Vec<u32>,
    pub alive: Vec<bool>,
    counter: Vec<u32>,
    hits: Vec<u32>,
    touched: Vec<u32>,
    // Verlet list (CSR, both directions) and the positions it was built at
    nbr_start: Vec<usize>,
    nbr: Vec<u32>,
    x_built: Vec<Vec3>,
    /// The list's pairs once each (j > i, in the list's order), for the
    /// step's first pass: derived from the list, so not saved.
    #[serde(skip)]
    ahead: NeighbourList,
    skin: f64,
    /// Merged particles since the last build (their lists are incomplete).
    grown: Vec<u32>,
    /// Fast particles of this step: moved too far since the build for
    /// their lists to hold. Their partners come from a cell search each
    /// step (`extra`, both directions), not from the list.
    outrun: Vec<bool>,
    /// Particle-steps that took their partners from the cell search.
    pub outrun_searches: u64,
    /// For tests and comparisons: rebuild the list every step with a skin
    /// that covers the fastest particle, so no cell search is needed.
    pub always_rebuild: bool,
    extra: NeighbourList,
    queue: EventQueue,
    /// Impulse the walls gave the spheres, per wall (x−, x+, y−, y+, z−, z+), N s.
    pub wall_impulse: [Vec3; 6],
    /// Totals: particle–particle and wall collisions, events popped, list builds.
    pub collisions: u64,
    pub wall_collisions: u64,
    pub events: u64,
    pub builds: u64,
    /// Wall time of the list builds, first predictions and events.
    #[serde(skip)]
    pub times: PhaseTimes,
    /// The work of the steps since this process made or read the bed (not
    /// saved: a measure of the run, not its state).
    #[serde(skip)]
    pub work: Work,
}

/// What the steps' event machinery did, counted for `micro-dpm bench`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Work {
    /// Predictions inside the steps' events (after a collision, a wall
    /// contact or a stale event), and the partners each looked through
    /// (its listed and searched neighbours and the grown particles).
    pub predictions: u64,
    pub partners: u64,
    /// Pair tests of the steps' first passes (each listed or searched pair
    /// once, both directions of a searched one).
    pub first_pass_tests: u64,
}

impl HardSpheres {
    pub fn new(
        size: Vec3,
        contact: Contact,
        elastic_below_m_s: f64,
        max_collisions_per_step: u32,
        bodies: &[Body],
    ) -> Self {
        let n = bodies.len();
        let d_min = bodies
            .iter()
            .map(|b| 2.0 * b.radius)
            .fold(f64::INFINITY, f64::min);
        let mut s = HardSpheres {
            size,
            contact,
            elastic_below_m_s,
            tc_s: 0.0,
            last_hit: vec![f64::NEG_INFINITY; n],
            clock: 0.0,
            freeze_after: 0,
            elastic_walls: false,
            frozen: vec![false; n],
            freezes: 0,
            max_collisions_per_step,
            kin: bodies
                .iter()
                .map(|b| Kin {
                    x: b.x,
                    t: 0.0,
                    v: b.v,
                    radius: b.radius,
                })
                .collect(),
            omega: vec![Vec3::zeros(); n],
            mass: bodies.iter().map(|b| b.mass).collect(),
            class: bodies.iter().map(|b| b.class).collect(),
            alive: vec![true; n],
            counter: vec![0; n],
            hits: vec![0; n],
            touched: Vec::new(),
            nbr_start: vec![0; n + 1],
            nbr: Vec::new(),
            x_built: Vec::new(),
            ahead: NeighbourList::default(),
            skin: 0.2 * d_min,
            grown: Vec::new(),
            outrun: vec![false; n],
            outrun_searches: 0,
            always_rebuild: false,
            extra: NeighbourList::from_entries(n, std::iter::empty()),
            queue: EventQueue::default(),
            wall_impulse: [Vec3::zeros(); 6],
            work: Work::default(),
            collisions: 0,
            wall_collisions: 0,
            events: 0,
            builds: 0,
            times: PhaseTimes::default(),
        };
        s.build(0.0);
        s
    }

    pub fn len(&self) -> usize {
        self.kin.len()
    }

    pub fn is_empty(&self) -> bool {
        self.kin.is_empty()
    }

    /// Listed neighbours per live particle in the current Verlet list.
    pub fn neighbours_per_particle(&self) -> f64 {
        self.nbr.len() as f64 / self.alive_count().max(1) as f64
    }

    /// The smallest radius of the live spheres, m (infinite if none).
    pub fn smallest_live_radius(&self) -> f64 {
        self.kin
            .iter()
            .zip(&self.alive)
            .filter(|(_, a)| **a)
            .map(|(k, _)| k.radius)
            .fold(f64::INFINITY, f64::min)
    }

    pub fn alive_count(&self) -> usize {
        self.alive.iter().filter(|&&a| a).count()
    }

    /// Rebuilds the Verlet list with a skin fit for speeds up to `v_max`
    /// over a flow step `dt`.
    fn build(&mut self, v_max_dt: f64) {
        let d_min = 2.0 * self.smallest_live_radius();
        // wide enough that a fresh list stays valid for a few steps at the
        // fastest speed (the validity test needs 4 v dt < skin)
        self.skin = (20.0 * v_max_dt)
            .min(d_min)
            .max(0.3 * d_min)
            .max(6.0 * v_max_dt);
        let list = crate::bed::neighbours::build(&self.kin, &self.alive, self.size, self.skin);
        self.ahead = list.ahead();
        (self.nbr_start, self.nbr) = (list.start, list.nbr);
        self.x_built = self.kin.iter().map(|k| k.x).collect();
        self.grown.clear();
        self.builds += 1;
    }

    /// How far each particle may be from where the list was built by the
    /// end of a step `dt`: its distance from there plus twice its speed
    /// times `dt` (a collision may speed it up), and the largest speed.
    fn reach_since_build(&self, dt: f64) -> (Vec<f64>, f64) {
        let reach: Vec<(f64, f64)> = (0..self.len())
            .into_par_iter()
            .map(|i| {
                if self.alive[i] {
                    let vi = self.kin[i].v.norm();
                    ((self.kin[i].x - self.x_built[i]).norm() + 2.0 * vi * dt, vi)
                } else {
                    (0.0, 0.0)
                }
            })
            .collect();
        let v_max = reach.iter().map(|r| r.1).fold(0.0, f64::max);
        (reach.into_iter().map(|r| r.0).collect(), v_max)
    }

    /// Makes the step's pairs complete: a pair of particles that each
    /// stayed within half a skin of their build positions is in the list;
    /// for the few that did not (fast particles), the partners they can
    /// meet within `dt` are found by a cell search into `extra`, both
    /// directions. The whole list is rebuilt when more than one particle in
    /// [`OUTRUN_SHARE`] outran it.
    fn cover_pairs(&mut self, dt: f64) {
        let (mut reach, mut v_max) = self.reach_since_build(dt);
        let outran = |reach: &[f64], skin: f64| reach.iter().filter(|&&r| r >= 0.5 * skin).count();
        let rebuild_for = if self.always_rebuild {
            Some(v_max)
        } else if outran(&reach, self.skin) * OUTRUN_SHARE > self.alive_count() {
            Some(self.typical_speed())
        } else {
            None
        };
        if let Some(speed) = rebuild_for {
            self.build(speed * dt);
            (reach, v_max) = self.reach_since_build(dt);
        }
        let half = 0.5 * self.skin;
        for (o, r) in self.outrun.iter_mut().zip(&reach) {
            *o = *r >= half;
        }
        let outran = outran(&reach, self.skin);
        self.outrun_searches += outran as u64;
        if outran == 0 {
            self.extra = NeighbourList::from_entries(self.len(), std::iter::empty());
            return;
        }
        let r_max = largest_live_radius(&self.kin, &self.alive);
        let grid = CellGrid::new(
            &self.kin,
            &self.alive,
            self.size,
            2.0 * r_max + 4.0 * v_max * dt,
        );
        let mut pairs: Vec<(usize, u32)> = Vec::new();
        for j in (0..self.len()).filter(|&j| self.outrun[j] && self.alive[j]) {
            let vj = self.kin[j].v.norm();
            grid.for_each_near(&self.kin[j].x, |k| {
                let reach = self.kin[j].radius
                    + self.kin[k].radius
                    + 2.0 * (vj + self.kin[k].v.norm()) * dt;
                if k != j && (self.kin[j].x - self.kin[k].x).norm_squared() < reach * reach {
                    pairs.push((j, k as u32));
                    if !self.outrun[k] {
                        pairs.push((k, j as u32));
                    }
                }
            });
        }
        self.extra = NeighbourList::from_entries(self.len(), pairs.into_iter());
    }

    /// A speed most particles stay below (the 90th percentile), m/s: the
    /// skin is fit to it, and the faster few are searched for each step.
    fn typical_speed(&self) -> f64 {
        let mut speeds: Vec<f64> = (0..self.len())
            .filter(|&i| self.alive[i])
            .map(|i| self.kin[i].v.norm())
            .collect();
        if speeds.is_empty() {
            return 0.0;
        }
        let k = (speeds.len() * 9 / 10).min(speeds.len() - 1);
        *speeds.select_nth_unstable_by(k, f64::total_cmp).1
    }

    #[inline(always)]
    fn position(&self, i: usize, t: f64) -> Vec3 {
        self.kin[i].at(t)
    }

    fn advance(&mut self, i: usize, t: f64) {
        self.kin[i].x = self.position(i, t);
        self.kin[i].t = t;
    }

    /// The time (from `now`) at which `a` (positioned at `now`) and j
    /// touch, if they approach and touch within `horizon`.
    #[inline(always)]
    fn time_to(&self, a: &Mover, j: usize, now: f64, horizon: f64) -> Option<f64> {
        let dx = a.x - self.position(j, now);
        let dv = a.v - self.kin[j].v;
        let b = dx.dot(&dv);
        let sigma = a.radius + self.kin[j].radius;
        let c = dx.norm_squared() - sigma * sigma;
        // receding (b ≥ 0), or out of reach within the horizon (the root is
        // ≥ c / (−2b)): most listed pairs, and they need no square root.
        // One branch, not two: each test alone is a coin flip for the
        // branch predictor, and the optimiser splits a plain `|` of the two
        // back into two branches unless the result is hidden from it.
        if std::hint::black_box((b >= 0.0) | (c > -2.0 * b * horizon)) {
            return None;
        }
        let vv = dv.norm_squared();
        let disc = b * b - vv * c;
        if disc < 0.0 {
            return None;
        }
        // the smaller root; clamped at 0 for pairs already touching
        let tau = if c <= 0.0 {
            0.0
        } else {
            c / (-b + disc.sqrt())
        };
        Some(tau)
    }

    /// i's earliest wall contact from `now`, if it may come within
    /// `horizon`: walls clearly farther than the particle travels in
    /// `horizon` are skipped without a division (the callers compare the
    /// times exactly).
    fn wall_time(&self, i: usize, now: f64, horizon: f64) -> Option<(f64, u32)> {
        let p = self.position(i, now);
        let r = self.kin[i].radius;
        let mut best: Option<(f64, u32)> = None;
        for a in 0..3 {
            let u = self.kin[i].v[a];
            let (gap, side) = if u < 0.0 {
                (p[a] - r, 0)
            } else if u > 0.0 {
                (self.size[a] - r - p[a], 1)
            } else {
                continue;
            };
            if gap > u.abs() * horizon * (1.0 + 1e-9) {
                continue;
            }
            let tau = (gap / u.abs()).max(0.0);
            if best.is_none_or(|b| tau < b.0) {
                best = Some((tau, WALL + 2 * a as u32 + side));
            }
        }
        best
    }

    /// Queues i's earliest event before `end` (one event per particle,
    /// Lubachevsky's scheme): with its listed neighbours and the grown
    /// particles, or with the walls. A pair event whose partner has changed
    /// since is found stale when popped and i is predicted again then; the
    /// partner, having changed, predicted its own events with i.
    fn predict(&mut self, i: usize, now: f64, end: f64) {
        self.work.predictions += 1;
        self.work.partners += self.partners_of(i);
        if let Some(e) = self.next_event(i, now, end) {
            self.queue.push(e);
        }
    }

    /// How many partners [`Self::next_event`] looks through for i.
    fn partners_of(&self, i: usize) -> u64 {
        let listed = |l: &[usize], k: usize| (l[k + 1] - l[k]) as u64;
        if self.grown.contains(&(i as u32)) {
            return self.len() as u64 - 1;
        }
        let own = if self.outrun[i] {
            0
        } else {
            listed(&self.nbr_start, i)
        };
        own + listed(&self.extra.start, i) + self.grown.len() as u64
    }

    /// i's earliest event before `end`, if any (pure: the step's first pass
    /// runs it for all particles in parallel).
    fn next_event(&self, i: usize, now: f64, end: f64) -> Option<Event> {
        // the best time so far and its partner (NO_PARTNER: none yet, and
        // the time is the step's end)
        let mut best = (end, NO_PARTNER);
        let mover = Mover {
            x: self.position(i, now),
            v: self.kin[i].v,
            radius: self.kin[i].radius,
        };
        if self.grown.contains(&(i as u32)) {
            for j in 0..self.len() {
                if j != i && self.alive[j] {
                    self.consider(&mover, j, now, end, &mut best);
                }
            }
        } else {
            if !self.outrun[i] {
                for &j in &self.nbr[self.nbr_start[i]..self.nbr_start[i + 1]] {
                    if self.alive[j as usize] {
                        self.consider(&mover, j as usize, now, end, &mut best);
                    }
                }
            }
            for &j in &self.extra.nbr[self.extra.start[i]..self.extra.start[i + 1]] {
                if self.alive[j as usize] {
                    self.consider(&mover, j as usize, now, end, &mut best);
                }
            }
            for &j in &self.grown {
                let j = j as usize;
                if j != i && self.alive[j] {
                    self.consider(&mover, j, now, end, &mut best);
                }
            }
        }
        if let Some((tau, wall)) = self.wall_time(i, now, best.0 - now)
            && now + tau <= end
            && (best.1 == NO_PARTNER || now + tau < best.0)
        {
            best = (now + tau, wall);
        }
        (best.1 != NO_PARTNER).then(|| self.event(i, best.0, best.1))
    }

    /// Offers partner j to `best` (time, partner) of the mover `a`: a
    /// partner is looked at only as far as the best time so far.
    #[inline(always)]
    fn consider(&self, a: &Mover, j: usize, now: f64, end: f64, best: &mut (f64, u32)) {
        if let Some(tau) = self.time_to(a, j, now, best.0 - now) {
            let t = now + tau;
            if t <= end && (best.1 == NO_PARTNER || t < best.0) {
                *best = (t, j as u32);
            }
        }
    }

    /// i's event at time `t` with partner (or wall code) `j`, stamped with
    /// the collision counters it is valid for.
    fn event(&self, i: usize, t: f64, j: u32) -> Event {
        Event {
            t,
            i: i as u32,
            j,
            ci: self.counter[i],
            cj: if j >= WALL {
                0
            } else {
                self.counter[j as usize]
            },
        }
    }

    /// Every particle's earliest event in a step of length `dt` that starts
    /// now (all particles at their step-start positions): what
    /// [`Self::next_event`] gives each one, but with each listed pair's
    /// contact time computed once, for both partners, in parallel over
    /// fixed chunks of particles; equal times go to the lower partner index.
    fn first_events(&self, dt: f64) -> Vec<Event> {
        const CHUNK: usize = 1024;
        let n = self.len();
        if !self.grown.is_empty() {
            return (0..n)
                .into_par_iter()
                .filter(|&i| self.alive[i])
                .filter_map(|i| self.next_event(i, 0.0, dt))
                .collect();
        }
        let mover = |i: usize| Mover {
            x: self.kin[i].x,
            v: self.kin[i].v,
            radius: self.kin[i].radius,
        };
        let meets: Vec<Vec<(f64, u32, u32)>> = (0..n.div_ceil(CHUNK))
            .into_par_iter()
            .map(|c| {
                let mut out = Vec::new();
                for i in (c * CHUNK..((c + 1) * CHUNK).min(n)).filter(|&i| self.alive[i]) {
                    let a = mover(i);
                    for &j in &self.ahead.nbr[self.ahead.start[i]..self.ahead.start[i + 1]] {
                        let j = j as usize;
                        if self.alive[j]
                            && let Some(tau) = self.time_to(&a, j, 0.0, dt)
                            && tau <= dt
                        {
                            out.push((tau, i as u32, j as u32));
                        }
                    }
                }
                out
            })
            .collect();
        let offer = |best: &mut Option<(f64, u32)>, t: f64, partner: u32| {
            if best.is_none_or(|b| t < b.0 || (t == b.0 && partner < b.1)) {
                *best = Some((t, partner));
            }
        };
        // a particle that outran the list takes its partners from `extra`
        let mut best: Vec<Option<(f64, u32)>> = vec![None; n];
        for &(t, i, j) in meets.iter().flatten() {
            if !self.outrun[i as usize] {
                offer(&mut best[i as usize], t, j);
            }
            if !self.outrun[j as usize] {
                offer(&mut best[j as usize], t, i);
            }
        }
        (0..n)
            .into_par_iter()
            .filter(|&i| self.alive[i])
            .filter_map(|i| {
                let mut b = best[i];
                let a = mover(i);
                for &j in &self.extra.nbr[self.extra.start[i]..self.extra.start[i + 1]] {
                    if self.alive[j as usize]
                        && let Some(tau) = self.time_to(&a, j as usize, 0.0, dt)
                        && tau <= dt
                    {
                        offer(&mut b, tau, j);
                    }
                }
                if let Some((tau, wall)) = self.wall_time(i, 0.0, b.map_or(dt, |b| b.0))
                    && tau <= dt
                    && b.is_none_or(|b| tau < b.0)
                {
                    b = Some((tau, wall));
                }
                b.map(|(t, j)| self.event(i, t, j))
            })
            .collect()
    }

    fn sphere(&self, i: usize) -> Sphere {
        Sphere {
            x: self.kin[i].x,
            v: self.kin[i].v,
            omega: self.omega[i],
            mass: self.mass[i],
            radius: self.kin[i].radius,
        }
    }

    fn contact_for(&mut self, normal_speed: f64, now: f64, i: usize, j: Option<usize>) -> Contact {
        let t = self.clock + now;
        let recent =
            t - self.last_hit[i] < self.tc_s || j.is_some_and(|j| t - self.last_hit[j] < self.tc_s);
        self.last_hit[i] = t;
        if let Some(j) = j {
            self.last_hit[j] = t;
        }
        if recent || normal_speed.abs() < self.elastic_below_m_s {
            Contact {
                restitution: 1.0,
                ..self.contact
            }
        } else {
            self.contact
        }
    }

    /// Would the merged sphere of i and j fit at time `now`?
    fn room_for(&self, i: usize, j: usize, now: f64, centre: &Vec3, radius: f64) -> bool {
        if (0..3).any(|a| centre[a] < radius || centre[a] > self.size[a] - radius) {
            return false;
        }
        (0..self.len()).all(|k| {
            k == i
                || k == j
                || !self.alive[k]
                || (self.position(k, now) - centre).norm() >= radius + self.kin[k].radius
        })
    }

    /// Merges j into i at time `now` if the merged sphere has room [T6.1]:
    /// at the mass centre, with the pair's mass, volume, momentum and spin
    /// angular momentum Σ I ω; j leaves the box. False (nothing changed)
    /// if there is no room.
    pub fn merge(&mut self, i: usize, j: usize, now: f64) -> bool {
        self.advance(i, now);
        self.advance(j, now);
        let m = self.mass[i] + self.mass[j];
        let centre = (self.kin[i].x * self.mass[i] + self.kin[j].x * self.mass[j]) / m;
        let radius = (self.kin[i].radius.powi(3) + self.kin[j].radius.powi(3)).cbrt();
        if !self.room_for(i, j, now, &centre, radius) {
            return false;
        }
        let spin = self.omega[i] * (0.4 * self.mass[i] * self.kin[i].radius.powi(2))
            + self.omega[j] * (0.4 * self.mass[j] * self.kin[j].radius.powi(2));
        self.kin[i].v = (self.kin[i].v * self.mass[i] + self.kin[j].v * self.mass[j]) / m;
        self.omega[i] = spin / (0.4 * m * radius * radius);
        self.kin[i].x = centre;
        self.mass[i] = m;
        self.kin[i].radius = radius;
        self.class[i] += self.class[j];
        self.alive[j] = false;
        self.kin[j].v = Vec3::zeros();
        self.omega[j] = Vec3::zeros();
        true
    }

    /// Moves every particle through one flow step of length `dt` (its
    /// velocity already holds the step's force kick). `try_merge(a, b)` is
    /// asked for each pair collision; the collisions are appended to `log`.
    pub fn step(
        &mut self,
        dt: f64,
        mut try_merge: impl FnMut(usize, usize) -> bool,
        log: &mut Vec<CollisionRecord>,
    ) -> Result<(), Collapse> {
        let mut clock = Instant::now();
        self.cover_pairs(dt);
        if self.ahead.start.len() != self.len() + 1 {
            // a bed read from a checkpoint: its list's pairs once each
            self.ahead = crate::bed::neighbours::ahead_of(&self.nbr_start, &self.nbr);
        }
        PhaseTimes::lap(&mut self.times.list_build_s, &mut clock);
        self.work.first_pass_tests += if self.grown.is_empty() {
            (self.ahead.nbr.len() + self.extra.nbr.len()) as u64
        } else {
            (0..self.len())
                .filter(|&i| self.alive[i])
                .map(|i| self.partners_of(i))
                .sum()
        };
        let first = self.first_events(dt);
        let expected = first.len();
        self.queue.start(dt, expected, first);
        PhaseTimes::lap(&mut self.times.prediction_s, &mut clock);
        while let Some(e) = self.queue.pop() {
            self.events += 1;
            let i = e.i as usize;
            if e.ci != self.counter[i] || !self.alive[i] {
                continue;
            }
            let now = e.t;
            if e.j >= WALL {
                let code = e.j - WALL;
                let (axis, side) = ((code / 2) as usize, code % 2);
                let mut n = Vec3::zeros();
                n[axis] = if side == 0 { 1.0 } else { -1.0 };
                self.advance(i, now);
                let mut a = self.sphere(i);
                let mut contact = self.contact_for(a.v.dot(&n), now, i, None);
                if self.elastic_walls {
                    contact = Contact {
                        restitution: 1.0,
                        friction: 0.0,
                        ..contact
                    };
                }
                let impulse = collide_wall(&contact, &mut a, &n);
                self.wall_impulse[code as usize] += impulse;
                (self.kin[i].v, self.omega[i]) = (a.v, a.omega);
                self.counter[i] = self.counter[i].wrapping_add(1);
                self.wall_collisions += 1;
                self.count_hit(i)?;
                self.predict(i, now, dt);
                continue;
            }
            let j = e.j as usize;
            if e.cj != self.counter[j] || !self.alive[j] {
                self.predict(i, now, dt);
                continue;
            }
            self.advance(i, now);
            self.advance(j, now);
            let (class_a, class_b) = (self.class[i], self.class[j]);
            self.collisions += 1;
            let mut outcome = Outcome::Rebound;
            if try_merge(i, j) {
                if self.merge(i, j, now) {
                    self.frozen[i] = false;
                    self.counter[i] = self.counter[i].wrapping_add(1);
                    self.counter[j] = self.counter[j].wrapping_add(1);
                    self.grown.push(i as u32);
                    log.push(CollisionRecord {
                        t_s: now,
                        class_a,
                        class_b,
                        outcome: Outcome::Merged,
                    });
                    self.predict(i, now, dt);
                    continue;
                }
                outcome = Outcome::Refused;
            }
            let mut a = self.sphere(i);
            let mut b = self.sphere(j);
            let n = (a.x - b.x).normalize();
            let contact = self.contact_for((a.v - b.v).dot(&n), now, i, Some(j));
            match (self.frozen[i], self.frozen[j]) {
                (false, false) => {
                    collide(&contact, &mut a, &mut b);
                }
                // a frozen sphere is a wall at rest
                (false, true) => {
                    collide_wall(&contact, &mut a, &n);
                }
                (true, false) => {
                    collide_wall(&contact, &mut b, &(-n));
                }
                (true, true) => {}
            }
            (self.kin[i].v, self.omega[i], self.kin[j].v, self.omega[j]) =
                (a.v, a.omega, b.v, b.omega);
            self.counter[i] = self.counter[i].wrapping_add(1);
            self.counter[j] = self.counter[j].wrapping_add(1);
            log.push(CollisionRecord {
                t_s: now,
                class_a,
                class_b,
                outcome,
            });
            self.count_hit(i)?;
            self.count_hit(j)?;
            self.predict(i, now, dt);
            self.predict(j, now, dt);
        }
        for i in 0..self.len() {
            if self.alive[i] {
                self.advance(i, dt);
            }
            self.kin[i].t = 0.0;
        }
        for &i in &self.touched {
            self.hits[i as usize] = 0;
            self.frozen[i as usize] = false;
        }
        self.touched.clear();
        self.clock += dt;
        PhaseTimes::lap(&mut self.times.events_s, &mut clock);
        if !self.grown.is_empty() {
            self.build(self.typical_speed() * dt);
            PhaseTimes::lap(&mut self.times.list_build_s, &mut clock);
        }
        Ok(())
    }

    fn count_hit(&mut self, i: usize) -> Result<(), Collapse> {
        if self.hits[i] == 0 {
            self.touched.push(i as u32);
        }
        self.hits[i] += 1;
        if self.freeze_after > 0 && self.hits[i] > self.freeze_after && !self.frozen[i] {
            self.frozen[i] = true;
            self.freezes += 1;
            self.kin[i].v = Vec3::zeros();
            self.omega[i] = Vec3::zeros();
            self.counter[i] = self.counter[i].wrapping_add(1);
        }
        if self.hits[i] > self.max_collisions_per_step {
            let p = self.kin[i].x;
            let collisions = self.hits[i];
            // leave the box consistent: everyone at the collision time's positions
            for &k in &self.touched {
                self.hits[k as usize] = 0;
                self.frozen[k as usize] = false;
            }
            self.touched.clear();
            return Err(Collapse {
                particle: i,
                class: self.class[i],
                x: p.x,
                y: p.y,
                z: p.z,
                collisions,
            });
        }
        Ok(())
    }

    /// The smallest gap between two live spheres or a sphere and a wall
    /// (negative: overlap), by brute force over all pairs: for tests.
    pub fn smallest_gap(&self) -> f64 {
        let mut g = f64::INFINITY;
        for i in 0..self.len() {
            if !self.alive[i] {
                continue;
            }
            for a in 0..3 {
                g = g.min(self.kin[i].x[a] - self.kin[i].radius);
                g = g.min(self.size[a] - self.kin[i].radius - self.kin[i].x[a]);
            }
            for j in i + 1..self.len() {
                if self.alive[j] {
                    let d = (self.kin[i].x - self.kin[j].x).norm();
                    g = g.min(d - self.kin[i].radius - self.kin[j].radius);
                }
            }
        }
        g
    }

    /// Total linear momentum of the live spheres.
    pub fn momentum(&self) -> Vec3 {
        (0..self.len())
            .filter(|&i| self.alive[i])
            .map(|i| self.kin[i].v * self.mass[i])
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// A merge [T6.1]: the merged sphere at the pair's mass centre with
    /// their mass, volume, momentum and spin angular momentum Σ I ω, its
    /// class the sum; refused, changing nothing, where the merged sphere
    /// would overlap another sphere or a wall.
    #[test]
    fn a_merge_keeps_mass_volume_momentum_and_spin_and_needs_room() {
        let body = |x: [f64; 3], v: [f64; 3], radius: f64, class: u32| Body {
            x: Vec3::from(x),
            v: Vec3::from(v),
            radius,
            mass: 2500.0 * 4.0 / 3.0 * std::f64::consts::PI * radius.powi(3),
            class,
        };
        let (ra, rb) = (1.0e-3, 1.26e-3);
        let pair = [
            body([0.010, 0.005, 0.010], [0.3, -0.1, 0.2], ra, 1),
            body([0.010 + ra + rb, 0.005, 0.010], [-0.2, 0.4, 0.1], rb, 2),
        ];
        let spheres = |extra: &[Body]| {
            let mut bodies = pair.to_vec();
            bodies.extend_from_slice(extra);
            let mut s = HardSpheres::new(
                Vec3::new(0.03, 0.01, 0.03),
                Contact::STUDY_TEXT,
                0.0,
                1000,
                &bodies,
            );
            s.omega[0] = Vec3::new(30.0, -5.0, 12.0);
            s.omega[1] = Vec3::new(-8.0, 20.0, 3.0);
            s
        };
        let mut s = spheres(&[body([0.020, 0.005, 0.020], [0.0; 3], ra, 1)]);
        let inertia = |s: &HardSpheres, k: usize| 0.4 * s.mass[k] * s.kin[k].radius.powi(2);
        let (m0, p0) = (s.mass[0] + s.mass[1], s.momentum());
        let centre = (s.kin[0].x * s.mass[0] + s.kin[1].x * s.mass[1]) / m0;
        let volume = ra.powi(3) + rb.powi(3);
        let spin = s.omega[0] * inertia(&s, 0) + s.omega[1] * inertia(&s, 1);
        assert!(s.merge(0, 1, 0.0));
        assert!(s.alive[0] && !s.alive[1] && s.alive[2]);
        assert_eq!(s.mass[0], m0);
        assert!((s.kin[0].radius.powi(3) - volume).abs() < 1e-15 * volume);
        assert!((s.kin[0].x - centre).norm() < 1e-15);
        assert!((s.momentum() - p0).norm() < 1e-15 * p0.norm());
        assert!((s.omega[0] * inertia(&s, 0) - spin).norm() < 1e-12 * spin.norm());
        assert_eq!(s.class[0], 3);

        // another sphere where the merged one would be, or a wall
        let merged = volume.cbrt();
        let in_the_way = body(
            [centre.x, centre.y, centre.z + merged + 0.9 * ra],
            [0.0; 3],
            ra,
            1,
        );
        let mut s = spheres(&[in_the_way]);
        let before = (
            s.kin.clone(),
            s.mass.clone(),
            s.omega.clone(),
            s.class.clone(),
        );
        assert!(!s.merge(0, 1, 0.0), "overlaps a sphere");
        assert_eq!(
            (
                s.kin.clone(),
                s.mass.clone(),
                s.omega.clone(),
                s.class.clone()
            ),
            before
        );
        assert!(s.alive.iter().all(|&a| a));
        let mut near_wall = pair.to_vec();
        for b in &mut near_wall {
            // the pair along y, the merged sphere (larger than each) past y = 0
            b.x.y = b.x.y - 0.005 + 1.05 * rb;
        }
        let mut s = HardSpheres::new(
            Vec3::new(0.03, 0.01, 0.03),
            Contact::STUDY_TEXT,
            0.0,
            1000,
            &near_wall,
        );
        assert!(!s.merge(0, 1, 0.0), "overlaps the wall y = 0");
        assert!(s.alive.iter().all(|&a| a));
    }

    /// The step's first prediction, pair by pair, gives every particle the
    /// same earliest event time as predicting each particle on its own,
    /// including the fast ones that take their partners from the search.
    #[test]
    fn the_first_prediction_pair_by_pair_equals_the_per_particle_one() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
        let size = Vec3::new(0.02, 0.006, 0.02);
        let mut bodies = Vec::new();
        for ix in 0..9 {
            for iy in 0..2 {
                for iz in 0..9 {
                    let k = bodies.len();
                    let speed = if k % 37 == 3 { 1.5 } else { 0.3 };
                    let mut v = Vec3::new(rng.random(), rng.random(), rng.random());
                    v = (v - Vec3::new(0.5, 0.5, 0.5)).normalize() * speed;
                    bodies.push(Body {
                        x: Vec3::new(
                            1.1e-3 + ix as f64 * 2.1e-3,
                            1.5e-3 + iy as f64 * 3.0e-3,
                            1.1e-3 + iz as f64 * 2.1e-3,
                        ),
                        v,
                        radius: 0.5e-3 * (1.0 + (k % 3) as f64).cbrt() * 0.95,
                        mass: 1e-6,
                        class: 1,
                    });
                }
            }
        }
        let mut s = HardSpheres::new(size, Contact::STUDY_TEXT, 0.0, 1000, &bodies);
        let mut log = Vec::new();
        let mut compared = 0;
        for _ in 0..40 {
            let dt = 4e-4;
            s.cover_pairs(dt);
            let mut pairwise: Vec<(u32, f64)> =
                s.first_events(dt).iter().map(|e| (e.i, e.t)).collect();
            let mut single: Vec<(u32, f64)> = (0..s.len())
                .filter_map(|i| s.next_event(i, 0.0, dt))
                .map(|e| (e.i, e.t))
                .collect();
            pairwise.sort_by_key(|a| a.0);
            single.sort_by_key(|a| a.0);
            assert_eq!(pairwise, single);
            compared += single.len();
            s.step(dt, |_, _| false, &mut log).unwrap();
        }
        assert!(
            s.outrun_searches > 0,
            "the fast ones should outrun the list"
        );
        assert!(
            compared > 500 && log.len() > 100,
            "{compared} events, {} collisions",
            log.len()
        );
    }
}
