//! The shear-box scene: the geometry of Smoluchowski's shear kernel
//! [docs/model.md §1, shear kernel]. No gas, no gravity: particles ride straight
//! lines on a prescribed linear shear u_x = Γ z and pass through each other;
//! a contact onset (the centres coming within R_i + R_j) counts as a
//! collision but changes nothing. The box is periodic in x and y and
//! sheared-periodic (Lees–Edwards) in z: the image above is shifted by
//! Γ L_z t in x and moves Γ L_z faster, so the shear is uniform everywhere.
//! The counted rate per class pair must then be (4/3) Γ (R_i + R_j)³ n_i n_j
//! (half that for a same-class pair) [T2.11].
//!
//! Contacts are found per time step over neighbour pairs from a cell list:
//! with |Δx(t)| > h = sqrt(σ² − Δy² − Δz²) and the pair approaching at
//! |Δu| = Γ|Δz|, the onset falls in the step when |Δx| − h ≤ |Δu| Δt. The
//! step keeps |Δu| Δt below a cell width, so no onset is skipped.

use crate::collision::Vec3;

/// A particle of the shear box: position at t = 0 and class.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tracer {
    pub x0: Vec3,
    pub radius: f64,
    pub class: u32,
}

/// The box and its shear rate.
#[derive(Debug, Clone)]
pub struct ShearBox {
    pub size_m: Vec3,
    pub shear_rate_per_s: f64,
    pub tracers: Vec<Tracer>,
}

impl ShearBox {
    /// x of tracer i at time t (in [0, L_x)).
    fn x_at(&self, i: usize, t: f64) -> f64 {
        let p = &self.tracers[i].x0;
        (p.x + self.shear_rate_per_s * p.z * t).rem_euclid(self.size_m.x)
    }

    /// Counts contact onsets per unordered class pair over [0, t_end) with
    /// steps of at most `dt_s`; returns (i, j, onsets) with i ≤ j.
    pub fn count_onsets(&self, t_end: f64, dt_s: f64) -> Vec<(u32, u32, u64)> {
        self.count_onsets_telling(t_end, dt_s, &mut |_| {})
    }

    /// [`ShearBox::count_onsets`], telling `progress` the time reached
    /// after every step (a long count shows how far it is).
    pub fn count_onsets_telling(
        &self,
        t_end: f64,
        dt_s: f64,
        progress: &mut dyn FnMut(f64),
    ) -> Vec<(u32, u32, u64)> {
        let n = self.tracers.len();
        let l = self.size_m;
        let g = self.shear_rate_per_s;
        let max_sigma = 2.0 * self.tracers.iter().map(|t| t.radius).fold(0.0, f64::max);
        // cells in y and z are fixed (particles move in x only); x cells
        // are rebuilt each step
        let cells = |len: f64| ((len / max_sigma).floor() as usize).max(3);
        let (cx, cy, cz) = (cells(l.x), cells(l.y), cells(l.z));
        // the fastest approach is Γ L_z (across the z boundary); keep it under a cell per step
        let dt = dt_s.min(0.5 * (l.x / cx as f64) / (g * l.z).max(1e-300));
        let steps = (t_end / dt).ceil() as usize;
        let dt = t_end / steps as f64;
        let yz_cell = |p: &Vec3| {
            let y = ((p.y / l.y * cy as f64) as usize).min(cy - 1);
            let z = ((p.z / l.z * cz as f64) as usize).min(cz - 1);
            (y, z)
        };
        let yz: Vec<(usize, usize)> = self.tracers.iter().map(|t| yz_cell(&t.x0)).collect();
        let mut counts = std::collections::BTreeMap::<(u32, u32), u64>::new();
        let mut grid: Vec<Vec<u32>> = vec![Vec::new(); cx * cy * cz];
        for s in 0..steps {
            let t = s as f64 * dt;
            progress(t);
            grid.iter_mut().for_each(Vec::clear);
            let xs: Vec<f64> = (0..n).map(|i| self.x_at(i, t)).collect();
            for i in 0..n {
                let x = ((xs[i] / l.x * cx as f64) as usize).min(cx - 1);
                let (y, z) = yz[i];
                grid[(x * cy + y) * cz + z].push(i as u32);
            }
            // the Lees–Edwards offset of the image above, at t
            let shift = (g * l.z * t).rem_euclid(l.x);
            for i in 0..n {
                let pi = self.tracers[i].x0;
                let xi = ((xs[i] / l.x * cx as f64) as usize).min(cx - 1) as isize;
                let (yi, zi) = yz[i];
                for dz in [-1isize, 0, 1] {
                    let zc = zi as isize + dz;
                    // Across the top, partners are images one box higher,
                    // shifted by Γ L_z t in x; across the bottom the same
                    // pairs are seen from the other side, so they are skipped.
                    let (zc, wrap) = if zc < 0 {
                        continue;
                    } else if zc >= cz as isize {
                        (0usize, 1.0)
                    } else {
                        (zc as usize, 0.0)
                    };
                    // an image's x cell is offset by the shift: scan the whole row then
                    let x_cells: Vec<usize> = if wrap == 0.0 {
                        (-1..=1)
                            .map(|dx| (xi + dx).rem_euclid(cx as isize) as usize)
                            .collect()
                    } else {
                        (0..cx).collect()
                    };
                    for xc in x_cells {
                        for dy in [-1isize, 0, 1] {
                            let yc = (yi as isize + dy).rem_euclid(cy as isize) as usize;
                            for &j in &grid[(xc * cy + yc) * cz + zc] {
                                let j = j as usize;
                                if wrap == 0.0 && j <= i {
                                    continue;
                                }
                                let pj = self.tracers[j].x0;
                                let dzv = pi.z - (pj.z + wrap * l.z);
                                let mut dyv = pi.y - pj.y;
                                dyv -= l.y * (dyv / l.y).round();
                                let sigma = self.tracers[i].radius + self.tracers[j].radius;
                                let h2 = sigma * sigma - dyv * dyv - dzv * dzv;
                                if h2 <= 0.0 {
                                    continue;
                                }
                                let mut dxv = xs[i] - (xs[j] + wrap * shift);
                                dxv -= l.x * (dxv / l.x).round();
                                let du = g * dzv;
                                let (dist, speed) = (dxv.abs() - h2.sqrt(), -dxv.signum() * du);
                                if dist > 0.0 && speed > 0.0 && dist <= speed * dt {
                                    let (a, b) = (self.tracers[i].class, self.tracers[j].class);
                                    *counts.entry((a.min(b), a.max(b))).or_default() += 1;
                                }
                            }
                        }
                    }
                }
            }
        }
        counts.into_iter().map(|((a, b), c)| (a, b, c)).collect()
    }
}
