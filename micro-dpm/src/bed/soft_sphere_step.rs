//! Soft spheres: a linear spring–dashpot contact with Coulomb friction,
//! the alternative to hard spheres that holds in dense, enduring contacts
//! [docs/model.md §2.3: the parameter table's spring constant].
//!
//! For spheres a and b with n from b to a, overlap
//! δ = R_a + R_b − |x_a − x_b| > 0 and the contact velocity
//! v_ab = (v_a − v_b) − (R_a ω_a + R_b ω_b) × n (as for hard spheres), the
//! force on a is
//!
//! ```text
//! F_n = (k δ − γ_n v_ab·n) n                       γ_n = 2 ζ sqrt(k m_ab)
//! F_t = −k_t ξ − γ_t v_t,  |F_t| ≤ μ_f |F_n|        k_t = 2/7 k, γ_t = 2/7 γ_n
//! ```
//!
//! with ζ from the restitution, e = exp(−π ζ / sqrt(1 − ζ²)), and ξ the
//! tangential spring, the integral of v_t over the contact, kept in the
//! tangent plane and cut back to the Coulomb limit when the contact slides
//! (Cundall & Strack). k_t = 2/7 k and γ_t = 2/7 γ_n give the tangential
//! oscillation (effective mass 2/7 m_ab for solid spheres) the normal one's
//! period and damping. The contact point halves the overlap, so the lever
//! arms are R − δ/2 (they add up to the distance of the centres and the
//! torques keep the angular momentum exactly); torque on each sphere
//! −(R − δ/2) n × F_t (b feels −F, at +(R_b − δ/2) n: the same sign, as for
//! hard spheres), and v_ab uses the same arms. A wall is a sphere of
//! infinite mass at rest. The dashpot is not cut at zero force, so a
//! binary contact returns exactly the restitution e.
//!
//! Each flow step is cut into equal substeps h ≤ t_c/20, t_c = π sqrt(m_ab/k) of the lightest pair
//! (the scene checks this); each substep computes every contact force (in
//! parallel, each particle from its own side of the list, so the forces of
//! a pair are exact negatives and the run is deterministic), then moves by
//! symplectic Euler, with the flow step's body forces (gravity, drag,
//! pressure gradient, fixed over the step [T3.30]) spread evenly over its
//! substeps. A collision is a contact onset, counted once per
//! pair; aggregation is tried at the onset [T6.1] with the hard spheres'
//! merge ([`HardSpheres::merge`]).
//!
//! The particle state (positions, velocities, classes) lives in the bed's
//! [`HardSpheres`]; this type adds the neighbour list and the springs.

use rayon::prelude::*;

use crate::bed::hard_sphere_step::{CollisionRecord, HardSpheres, Outcome};
use crate::bed::neighbours::{self, NeighbourList};
use crate::collision::Vec3;
use schemas::scene::ContactSpec;

/// Particles from which a substep's forces are computed in parallel (the
/// result is the same either way).
const PARALLEL_FROM: usize = 4000;

/// Substeps between checks of the neighbour list.
const CHECK_EVERY: u64 = 16;

/// Spring–dashpot parameters.
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone, Copy, PartialEq)]
pub struct SoftContact {
    /// Normal spring k, N/m.
    pub spring_n_per_m: f64,
    /// Damping ratio ζ (from the restitution).
    pub damping_ratio: f64,
    /// Coulomb friction μ_f.
    pub friction: f64,
}

impl SoftContact {
    pub fn from_spec(c: &ContactSpec) -> Self {
        SoftContact {
            spring_n_per_m: c.spring_constant_n_per_m,
            damping_ratio: schemas::bed_spec::damping_ratio(c.restitution),
            friction: c.friction,
        }
    }

    /// Normal and tangential force on a (n from b to a) for overlap δ,
    /// contact velocity `v_ab`, reduced mass m_ab and the tangential spring
    /// ξ (updated over `h`).
    fn force(
        &self,
        n: &Vec3,
        delta: f64,
        v_ab: &Vec3,
        m_ab: f64,
        xi: &mut Vec3,
        h: f64,
    ) -> (Vec3, Vec3) {
        let k = self.spring_n_per_m;
        let gamma_n = 2.0 * self.damping_ratio * (k * m_ab).sqrt();
        let (k_t, gamma_t) = (2.0 / 7.0 * k, 2.0 / 7.0 * gamma_n);
        let vn = v_ab.dot(n);
        let fn_ = k * delta - gamma_n * vn;
        let vt = v_ab - n * vn;
        *xi -= n * n.dot(xi);
        *xi += vt * h;
        let mut ft = -(*xi * k_t) - vt * gamma_t;
        let limit = self.friction * fn_.abs();
        let ft_norm = ft.norm();
        if ft_norm > limit {
            ft *= limit / ft_norm;
            *xi = -(ft + vt * gamma_t) / k_t;
        }
        (n * fn_, ft)
    }
}

/// One side of one listed pair: is it touching, and its tangential spring.
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone, Copy, Default, PartialEq)]
struct Slot {
    touching: bool,
    xi: Vec3,
}

/// The springs of the walls on one particle (x−, x+, y−, y+, z−, z+).
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone, Copy, Default, PartialEq)]
struct WallSlots([Slot; 6]);

/// A step stopped by a non-finite force (a step far too long for the spring).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "soft spheres: the contact force on particle {particle} is not finite after substep {substep} (the substep {substep_s:.3e} s does not resolve the contact; lower `contact.particle_step_s`)"
)]
pub struct SoftBlowUp {
    pub particle: usize,
    pub substep: u64,
    pub substep_s: f64,
}

/// The soft-sphere contact machinery of a bed.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct SoftSpheres {
    pub contact: SoftContact,
    /// Longest substep, s.
    pub max_substep_s: f64,
    list: NeighbourList,
    slots: Vec<Slot>,
    walls: Vec<WallSlots>,
    x_built: Vec<Vec3>,
    skin: f64,
    rebuild: bool,
    /// Per particle, this substep: its side of the contacts, and its pair
    /// onsets with a larger index.
    sides: Vec<Side>,
    onsets: Vec<Vec<u32>>,
    /// Substeps taken, list builds.
    pub substeps: u64,
    pub builds: u64,
}

/// What one particle's side of its contacts gives in a substep.
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone, Copy, Default, PartialEq)]
struct Side {
    force: Vec3,
    torque: Vec3,
    /// Force of the wall touched on each axis (x, y, z), if any.
    wall_force: [Vec3; 3],
    wall_onsets: u32,
}

impl SoftSpheres {
    pub fn new(contact: SoftContact, max_substep_s: f64, s: &HardSpheres) -> Self {
        let mut soft = SoftSpheres {
            contact,
            max_substep_s,
            list: NeighbourList::default(),
            slots: Vec::new(),
            walls: vec![WallSlots::default(); s.len()],
            x_built: Vec::new(),
            skin: 0.0,
            rebuild: true,
            sides: vec![Side::default(); s.len()],
            onsets: vec![Vec::new(); s.len()],
            substeps: 0,
            builds: 0,
        };
        soft.build(s);
        soft
    }

    /// Rebuilds the list, keeping the springs of the pairs still listed.
    fn build(&mut self, s: &HardSpheres) {
        let d_min = 2.0 * s.smallest_live_radius();
        self.skin = 0.2 * d_min;
        let list = neighbours::build(&s.kin, &s.alive, s.size, self.skin);
        let mut slots = vec![Slot::default(); list.nbr.len()];
        if !self.list.nbr.is_empty() {
            for i in 0..s.len() {
                let old = &self.list.nbr[self.list.start[i]..self.list.start[i + 1]];
                let (new, kept) = (
                    &list.nbr[list.start[i]..list.start[i + 1]],
                    &mut slots[list.start[i]..list.start[i + 1]],
                );
                for (j, slot) in new.iter().zip(kept) {
                    if let Some(p) = old.iter().position(|o| o == j) {
                        *slot = self.slots[self.list.start[i] + p];
                    }
                }
            }
        }
        self.list = list;
        self.slots = slots;
        self.x_built = s.kin.iter().map(|k| k.x).collect();
        self.rebuild = false;
        self.builds += 1;
    }

    /// Substeps per flow step of length `dt`.
    pub fn substeps_per(&self, dt: f64) -> u64 {
        (dt / self.max_substep_s).ceil().max(1.0) as u64
    }

    /// Moves every particle through one flow step of length `dt`, in which
    /// the step's body forces (gravity, drag, pressure) change particle i's
    /// velocity by `kick[i]`, spread evenly over the substeps (an impulse
    /// at the step's start would ring the packing's contact springs);
    /// `try_merge(a, b)` is asked at each pair contact onset, the onsets are
    /// appended to `log`.
    pub fn step(
        &mut self,
        s: &mut HardSpheres,
        dt: f64,
        kick: &[Vec3],
        mut try_merge: impl FnMut(usize, usize) -> bool,
        log: &mut Vec<CollisionRecord>,
    ) -> Result<(), SoftBlowUp> {
        let subs = self.substeps_per(dt);
        let h = dt / subs as f64;
        for sub in 0..subs {
            // every CHECK_EVERY substeps: can a pair meet before the next
            // check that the list misses? (speeds at most doubled between
            // checks: contacts pass on at most the fastest speed)
            if self.rebuild || sub % CHECK_EVERY == 0 {
                let (mut moved, mut v_max) = (0.0f64, 0.0f64);
                for i in (0..s.len()).filter(|&i| s.alive[i]) {
                    moved = moved.max((s.kin[i].x - self.x_built[i]).norm_squared());
                    v_max = v_max.max(s.kin[i].v.norm_squared());
                }
                let reach = moved.sqrt() + 2.0 * v_max.sqrt() * h * CHECK_EVERY as f64;
                if self.rebuild || 2.0 * reach >= self.skin {
                    self.build(s);
                }
            }
            self.forces(s, h);
            let t = (sub + 1) as f64 * h;
            #[allow(clippy::needless_range_loop)] // i indexes six arrays
            for i in 0..s.len() {
                if !s.alive[i] {
                    continue;
                }
                let side = &self.sides[i];
                if !(side
                    .force
                    .iter()
                    .chain(side.torque.iter())
                    .all(|c| c.is_finite()))
                {
                    return Err(SoftBlowUp {
                        particle: i,
                        substep: self.substeps,
                        substep_s: h,
                    });
                }
                let inertia = 0.4 * s.mass[i] * s.kin[i].radius * s.kin[i].radius;
                let k = &mut s.kin[i];
                k.v += side.force * (h / s.mass[i]) + kick[i] / subs as f64;
                s.omega[i] += side.torque * (h / inertia);
                k.x += k.v * h;
                if side.wall_onsets > 0
                    || side
                        .wall_force
                        .iter()
                        .any(|f| f.x != 0.0 || f.y != 0.0 || f.z != 0.0)
                {
                    for (axis, f) in side.wall_force.iter().enumerate() {
                        // the wall on this axis is the one the particle is nearer
                        let upper = s.kin[i].x[axis] > 0.5 * s.size[axis];
                        s.wall_impulse[2 * axis + upper as usize] += f * h;
                    }
                    s.wall_collisions += side.wall_onsets as u64;
                }
            }
            for i in 0..s.len() {
                if self.onsets[i].is_empty() {
                    continue;
                }
                for k in 0..self.onsets[i].len() {
                    let j = self.onsets[i][k] as usize;
                    if !(s.alive[i] && s.alive[j]) {
                        continue;
                    }
                    let (class_a, class_b) = (s.class[i], s.class[j]);
                    s.collisions += 1;
                    let outcome = if try_merge(i, j) {
                        if s.merge(i, j, 0.0) {
                            self.rebuild = true;
                            self.walls[i] = WallSlots::default();
                            Outcome::Merged
                        } else {
                            Outcome::Refused
                        }
                    } else {
                        Outcome::Rebound
                    };
                    log.push(CollisionRecord {
                        t_s: t,
                        class_a,
                        class_b,
                        outcome,
                    });
                }
                self.onsets[i].clear();
            }
            self.substeps += 1;
            s.events += 1;
        }
        Ok(())
    }

    /// Every live particle's contact force and torque over a substep `h`
    /// into `sides` and `onsets`, updating the springs; in parallel for
    /// large beds, one particle's side at a time.
    fn forces(&mut self, s: &HardSpheres, h: f64) {
        let (list, contact) = (&self.list, self.contact);
        let n = s.len();
        if n >= PARALLEL_FROM {
            let mut slots: Vec<&mut [Slot]> = Vec::with_capacity(n);
            let mut rest: &mut [Slot] = &mut self.slots;
            for i in 0..n {
                let (mine, tail) = rest.split_at_mut(list.start[i + 1] - list.start[i]);
                slots.push(mine);
                rest = tail;
            }
            slots
                .into_par_iter()
                .zip(self.walls.par_iter_mut())
                .zip(self.sides.par_iter_mut())
                .zip(self.onsets.par_iter_mut())
                .enumerate()
                .for_each(|(i, (((slots, walls), side), onsets))| {
                    contact_side(i, s, list, &contact, h, slots, walls, side, onsets)
                });
        } else {
            // below a few thousand particles a substep is too short to share
            let mut rest: &mut [Slot] = &mut self.slots;
            for i in 0..n {
                let (slots, tail) = rest.split_at_mut(list.start[i + 1] - list.start[i]);
                rest = tail;
                contact_side(
                    i,
                    s,
                    list,
                    &contact,
                    h,
                    slots,
                    &mut self.walls[i],
                    &mut self.sides[i],
                    &mut self.onsets[i],
                );
            }
        }
    }
}

/// Particle i's side of its contacts over a substep `h`: its force and
/// torque into `side`, its new pair contacts with larger indices into
/// `onsets`; its springs updated.
#[allow(clippy::too_many_arguments)]
fn contact_side(
    i: usize,
    s: &HardSpheres,
    list: &NeighbourList,
    contact: &SoftContact,
    h: f64,
    slots: &mut [Slot],
    walls: &mut WallSlots,
    side: &mut Side,
    onsets: &mut Vec<u32>,
) {
    *side = Side::default();
    if !s.alive[i] {
        return;
    }
    let (xi, ri, mi) = (s.kin[i].x, s.kin[i].radius, s.mass[i]);
    for (slot, &j) in slots
        .iter_mut()
        .zip(&list.nbr[list.start[i]..list.start[i + 1]])
    {
        let j = j as usize;
        let d = xi - s.kin[j].x;
        let sigma = ri + s.kin[j].radius;
        let dist2 = d.norm_squared();
        if dist2 >= sigma * sigma || !s.alive[j] {
            if slot.touching {
                *slot = Slot::default();
            }
            continue;
        }
        let dist = dist2.sqrt();
        let nrm = d / dist;
        if !slot.touching {
            slot.touching = true;
            if j > i {
                onsets.push(j as u32);
            }
        }
        // the contact point halves the overlap: lever arms R − δ/2 add up
        // to the distance, so the contact's torques keep the angular
        // momentum exactly
        let delta = sigma - dist;
        let (arm_i, arm_j) = (ri - 0.5 * delta, s.kin[j].radius - 0.5 * delta);
        let v_ab =
            (s.kin[i].v - s.kin[j].v) - (s.omega[i] * arm_i + s.omega[j] * arm_j).cross(&nrm);
        let m_ab = mi * s.mass[j] / (mi + s.mass[j]);
        let (f_n, f_t) = contact.force(&nrm, delta, &v_ab, m_ab, &mut slot.xi, h);
        side.force += f_n + f_t;
        side.torque -= nrm.cross(&f_t) * arm_i;
    }
    for (w, slot) in walls.0.iter_mut().enumerate() {
        let (axis, upper) = (w / 2, w % 2 == 1);
        let gap = if upper {
            s.size[axis] - xi[axis]
        } else {
            xi[axis]
        };
        if gap >= ri {
            if slot.touching {
                *slot = Slot::default();
            }
            continue;
        }
        let mut nrm = Vec3::zeros();
        nrm[axis] = if upper { -1.0 } else { 1.0 };
        if !slot.touching {
            slot.touching = true;
            side.wall_onsets += 1;
        }
        // the contact point is on the wall, `gap` from the centre
        let v_ab = s.kin[i].v - (s.omega[i] * gap).cross(&nrm);
        let (f_n, f_t) = contact.force(&nrm, ri - gap, &v_ab, mi, &mut slot.xi, h);
        side.force += f_n + f_t;
        side.torque -= nrm.cross(&f_t) * gap;
        side.wall_force[axis] += f_n + f_t;
    }
}
