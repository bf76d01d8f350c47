//! Event-driven hard spheres [docs/model.md §2.3]: a priority queue of
//! predicted events, a cell list, lazy particle motion and collision
//! counters that make stale events detectable (Lubachevsky 1991).
//!
//! Each particle keeps its own time; between events it moves on a straight
//! line. A pair event is the smaller positive root of |Δx + Δv τ| = R_a + R_b
//! for approaching pairs (Δx·Δv < 0); a cell event is the time a particle
//! leaves its cell. After a collision both particles' counters change, so
//! every event predicted with the old counters is skipped when popped; a
//! cell crossing keeps the counter (the trajectory is unchanged) and only
//! adds predictions with the particles of the new neighbourhood. O(log N)
//! per event.
//!
//! This engine runs a periodic box (the granular-gas scene); the bed adds
//! walls and flow steps on top of the same queue.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use crate::collision::{Contact, Sphere, Vec3, collide};

#[derive(Debug, Clone, Copy, PartialEq)]
struct Event {
    t: f64,
    i: u32,
    /// Partner, or `CELL` for a cell crossing.
    j: u32,
    ci: u64,
    cj: u64,
}

const CELL: u32 = u32::MAX;

impl Eq for Event {}
impl Ord for Event {
    fn cmp(&self, other: &Self) -> Ordering {
        // a min-heap on time, ties broken by the particle ids (determinism)
        other
            .t
            .total_cmp(&self.t)
            .then_with(|| other.i.cmp(&self.i))
            .then_with(|| other.j.cmp(&self.j))
    }
}
impl PartialOrd for Event {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// A periodic box of hard spheres.
pub struct PeriodicBox {
    pub side_m: f64,
    pub contact: Contact,
    x: Vec<Vec3>,
    v: Vec<Vec3>,
    omega: Vec<Vec3>,
    t_last: Vec<f64>,
    counter: Vec<u64>,
    pub radius: Vec<f64>,
    pub mass: Vec<f64>,
    pub class: Vec<u32>,
    cells_per_side: usize,
    cell_size: f64,
    cell_of: Vec<usize>,
    cells: Vec<Vec<u32>>,
    queue: BinaryHeap<Event>,
    t: f64,
    /// Collisions processed, and events popped (stale ones included).
    pub collisions: u64,
    pub events: u64,
}

impl PeriodicBox {
    /// Spheres at positions `x` (inside [0, side)³, not overlapping) with
    /// velocities `v`. Cells are at least the largest diameter wide.
    pub fn new(side_m: f64, contact: Contact, spheres: Vec<(Vec3, Vec3, f64, f64, u32)>) -> Self {
        let max_d = spheres.iter().map(|s| 2.0 * s.2).fold(0.0, f64::max);
        let cells_per_side = ((side_m / max_d).floor() as usize).max(3);
        let cell_size = side_m / cells_per_side as f64;
        let n = spheres.len();
        let mut b = PeriodicBox {
            side_m,
            contact,
            x: spheres.iter().map(|s| s.0).collect(),
            v: spheres.iter().map(|s| s.1).collect(),
            omega: vec![Vec3::zeros(); n],
            t_last: vec![0.0; n],
            counter: vec![0; n],
            radius: spheres.iter().map(|s| s.2).collect(),
            mass: spheres.iter().map(|s| s.3).collect(),
            class: spheres.iter().map(|s| s.4).collect(),
            cells_per_side,
            cell_size,
            cell_of: vec![0; n],
            cells: vec![Vec::new(); cells_per_side.pow(3)],
            queue: BinaryHeap::new(),
            t: 0.0,
            collisions: 0,
            events: 0,
        };
        for i in 0..n {
            let c = b.cell_index(&b.x[i]);
            b.cell_of[i] = c;
            b.cells[c].push(i as u32);
        }
        for i in 0..n {
            b.predict(i, None);
        }
        b
    }

    pub fn time_s(&self) -> f64 {
        self.t
    }

    pub fn len(&self) -> usize {
        self.x.len()
    }

    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Velocity of particle i (velocities only change at collisions).
    pub fn velocity(&self, i: usize) -> Vec3 {
        self.v[i]
    }

    fn cell_index(&self, p: &Vec3) -> usize {
        let n = self.cells_per_side;
        let [a, b, c] = [0, 1, 2]
            .map(|a| ((p[a] / self.cell_size).floor() as isize).rem_euclid(n as isize) as usize);
        (a * n + b) * n + c
    }

    fn position(&self, i: usize, t: f64) -> Vec3 {
        self.x[i] + self.v[i] * (t - self.t_last[i])
    }

    fn min_image(&self, mut d: Vec3) -> Vec3 {
        for a in 0..3 {
            d[a] -= self.side_m * (d[a] / self.side_m).round();
        }
        d
    }

    /// Moves particle i to the current time (wrapping it into the box).
    fn advance(&mut self, i: usize) {
        let mut p = self.position(i, self.t);
        for a in 0..3 {
            p[a] = p[a].rem_euclid(self.side_m);
        }
        self.x[i] = p;
        self.t_last[i] = self.t;
    }

    fn neighbour_cells(&self, c: usize) -> impl Iterator<Item = usize> + '_ {
        let n = self.cells_per_side as isize;
        let (a, b, cc) = (
            (c / (n * n) as usize) as isize,
            ((c / n as usize) % n as usize) as isize,
            (c % n as usize) as isize,
        );
        (-1..=1).flat_map(move |da| {
            (-1..=1).flat_map(move |db| {
                (-1..=1).map(move |dc| {
                    let (x, y, z) = (
                        (a + da).rem_euclid(n),
                        (b + db).rem_euclid(n),
                        (cc + dc).rem_euclid(n),
                    );
                    ((x * n + y) * n + z) as usize
                })
            })
        })
    }

    /// Queues i's next collision with every neighbour (but `skip`), and its
    /// next cell crossing.
    fn predict(&mut self, i: usize, skip: Option<usize>) {
        let t = self.t;
        let xi = self.position(i, t);
        let cells: Vec<usize> = self.neighbour_cells(self.cell_of[i]).collect();
        for c in cells {
            for k in 0..self.cells[c].len() {
                let j = self.cells[c][k] as usize;
                if j == i || Some(j) == skip {
                    continue;
                }
                let dx = self.min_image(xi - self.position(j, t));
                let dv = self.v[i] - self.v[j];
                let b = dx.dot(&dv);
                if b >= 0.0 {
                    continue;
                }
                let vv = dv.norm_squared();
                let sigma = self.radius[i] + self.radius[j];
                let disc = b * b - vv * (dx.norm_squared() - sigma * sigma);
                if disc < 0.0 {
                    continue;
                }
                let tau = ((-b - disc.sqrt()) / vv).max(0.0);
                self.queue.push(Event {
                    t: t + tau,
                    i: i as u32,
                    j: j as u32,
                    ci: self.counter[i],
                    cj: self.counter[j],
                });
            }
        }
        let (tau, _, _) = self.exit(i);
        if tau.is_finite() {
            self.queue.push(Event {
                t: t + tau,
                i: i as u32,
                j: CELL,
                ci: self.counter[i],
                cj: 0,
            });
        }
    }

    /// When particle i leaves its cell (from now), through which axis and
    /// in which direction. Computed from the stored cell, not from the
    /// position, so a particle on a face cannot be sent back and forth.
    fn exit(&self, i: usize) -> (f64, usize, isize) {
        let n = self.cells_per_side;
        let c = self.cell_of[i];
        let coords = [c / (n * n), (c / n) % n, c % n];
        let p = self.position(i, self.t);
        let mut best = (f64::INFINITY, 0, 0);
        for a in 0..3 {
            let u = self.v[i][a];
            let mut r = p[a] - coords[a] as f64 * self.cell_size;
            r -= self.side_m * (r / self.side_m).round();
            let (tau, dir) = if u > 0.0 {
                ((self.cell_size - r) / u, 1)
            } else if u < 0.0 {
                (-r / u, -1)
            } else {
                continue;
            };
            if tau < best.0 {
                best = (tau.max(0.0), a, dir);
            }
        }
        best
    }

    /// Processes events until time `t_end`; calls `on_collision(i, j)` for
    /// every collision, after it has been processed.
    pub fn run_until(&mut self, t_end: f64, mut on_collision: impl FnMut(&Self, usize, usize)) {
        while let Some(e) = self.queue.peek().copied() {
            if e.t > t_end {
                break;
            }
            self.queue.pop();
            self.events += 1;
            let i = e.i as usize;
            if e.ci != self.counter[i] || (e.j != CELL && e.cj != self.counter[e.j as usize]) {
                continue;
            }
            self.t = e.t;
            if e.j == CELL {
                self.advance(i);
                let (_, axis, dir) = self.exit(i);
                let n = self.cells_per_side;
                let old = self.cell_of[i];
                let mut coords = [old / (n * n), (old / n) % n, old % n];
                coords[axis] = (coords[axis] as isize + dir).rem_euclid(n as isize) as usize;
                let new = (coords[0] * n + coords[1]) * n + coords[2];
                self.cells[old].retain(|&k| k as usize != i);
                self.cells[new].push(i as u32);
                self.cell_of[i] = new;
                self.predict(i, None);
                continue;
            }
            let j = e.j as usize;
            self.advance(i);
            self.advance(j);
            // collide with b's image next to a
            let d = self.min_image(self.x[i] - self.x[j]);
            let mut a = Sphere {
                x: self.x[j] + d,
                v: self.v[i],
                omega: self.omega[i],
                mass: self.mass[i],
                radius: self.radius[i],
            };
            let mut b = Sphere {
                x: self.x[j],
                v: self.v[j],
                omega: self.omega[j],
                mass: self.mass[j],
                radius: self.radius[j],
            };
            collide(&self.contact, &mut a, &mut b);
            (self.v[i], self.omega[i], self.v[j], self.omega[j]) = (a.v, a.omega, b.v, b.omega);
            self.counter[i] += 1;
            self.counter[j] += 1;
            self.collisions += 1;
            on_collision(self, i, j);
            self.predict(i, None);
            self.predict(j, Some(i));
        }
        self.t = t_end;
    }

    /// The smallest gap between any two spheres (negative: overlap), by
    /// brute force: for tests.
    pub fn smallest_gap(&self) -> f64 {
        let n = self.len();
        let mut g = f64::INFINITY;
        for i in 0..n {
            for j in i + 1..n {
                let d = self
                    .min_image(self.position(i, self.t) - self.position(j, self.t))
                    .norm();
                g = g.min(d - self.radius[i] - self.radius[j]);
            }
        }
        g
    }

    pub fn kinetic_energy(&self) -> f64 {
        (0..self.len())
            .map(|i| 0.5 * self.mass[i] * self.v[i].norm_squared())
            .sum()
    }
}
