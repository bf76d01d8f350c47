//! The bed's kinetic state, sampled through a window: its granular
//! temperature, its solids fraction, and the particle–particle collision
//! rate that the Enskog theory of a polydisperse hard-sphere mixture
//! predicts from them (docs/model.md §2.6). Beside the counted rate, it
//! tells a bed whose collisions are those of a granular gas from one whose
//! counts are something else (a jammed packing that chatters).
//!
//! Cell by cell of the gas grid: each particle's fluctuation velocity is
//! its velocity less the mass-weighted mean velocity of the particles in
//! its cell (so that the bubbles' and the circulation's mean flows are not
//! counted as temperature); the cell's granular temperature θ_c is
//! Σ m |c|² / (3 Σ m) over its particles, and its predicted rate is
//! Σ_{i ≤ j} χ_ij π σ_ij² ḡ n_i n_j V_c (half for i = j), with the
//! Boublík–Grundke–Henderson–Lee–Levesque contact value χ_ij of
//! [`crate::theory::kinetic_theory`] and the mean relative speed
//! ḡ = 4 √(θ_c / π) of two Maxwellians of variance θ_c each. Cells whose
//! solids fraction reaches [`JAMMED_FRACTION`] are left out of the
//! prediction (χ diverges as the packing closes) and counted.

use crate::bed::gas::GasGrid;
use crate::bed::hard_sphere_step::HardSpheres;
use crate::theory::kinetic_theory::{Species, collision_rate};

/// Flow steps between two samples (0.01 s at the study's 1e-4 s step).
pub const SAMPLE_EVERY_STEPS: u64 = 100;

/// A cell's solids fraction from which it counts as jammed: random loose
/// packing of spheres (~0.55), beyond which the Carnahan–Starling form the
/// contact value extends has no fluid to describe.
pub const JAMMED_FRACTION: f64 = 0.55;

/// One sample of the bed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KineticSample {
    /// Mass-weighted granular temperature, m²/s².
    pub theta_m2_s2: f64,
    /// The solids fraction of a particle's cell, averaged over the
    /// particles.
    pub solids_fraction: f64,
    /// Particle–particle collisions per second the Enskog theory gives.
    pub enskog_collisions_per_s: f64,
    /// The fraction of the particles in jammed cells (left out above).
    pub jammed_fraction: f64,
}

/// Running sums of samples over a window (checkpointed with the bed).
#[derive(serde::Serialize, serde::Deserialize, Debug, Default, Clone, Copy, PartialEq)]
pub struct KineticSums {
    pub samples: u64,
    pub theta_m2_s2: f64,
    pub solids_fraction: f64,
    pub enskog_collisions_per_s: f64,
    pub jammed_fraction: f64,
}

impl KineticSums {
    pub fn add(&mut self, s: &KineticSample) {
        self.samples += 1;
        self.theta_m2_s2 += s.theta_m2_s2;
        self.solids_fraction += s.solids_fraction;
        self.enskog_collisions_per_s += s.enskog_collisions_per_s;
        self.jammed_fraction += s.jammed_fraction;
    }

    /// The mean sample, if any was taken.
    pub fn mean(&self) -> Option<KineticSample> {
        (self.samples > 0).then(|| {
            let n = self.samples as f64;
            KineticSample {
                theta_m2_s2: self.theta_m2_s2 / n,
                solids_fraction: self.solids_fraction / n,
                enskog_collisions_per_s: self.enskog_collisions_per_s / n,
                jammed_fraction: self.jammed_fraction / n,
            }
        })
    }
}

/// The gas cell holding the point (x, y, z), m (clamped to the grid).
fn cell_of(grid: &GasGrid, p: [f64; 3]) -> usize {
    let index = |x: f64, d: f64, n: usize| ((x / d).floor().max(0.0) as usize).min(n - 1);
    grid.cell(
        index(p[0], grid.dx, grid.nx),
        index(p[1], grid.dy, grid.ny),
        index(p[2], grid.dz, grid.nz),
    )
}

/// The live particles' state now: see the module's text.
pub fn sample(grid: &GasGrid, s: &HardSpheres, density_kg_m3: f64) -> KineticSample {
    // particles by (cell, class)
    let mut order: Vec<(usize, u32, usize)> = (0..s.len())
        .filter(|&i| s.alive[i])
        .map(|i| {
            let x = s.kin[i].x;
            (cell_of(grid, [x.x, x.y, x.z]), s.class[i], i)
        })
        .collect();
    order.sort_unstable();
    let volume = grid.cell_volume();
    let (mut energy, mut mass, mut phi_sum, mut rate) = (0.0, 0.0, 0.0, 0.0);
    let (mut particles, mut jammed) = (0usize, 0usize);
    for cell in order.chunk_by(|a, b| a.0 == b.0) {
        let (mut m, mut p) = (0.0, [0.0; 3]);
        let mut solids = 0.0;
        for &(_, _, i) in cell {
            let v = s.kin[i].v;
            m += s.mass[i];
            p[0] += s.mass[i] * v.x;
            p[1] += s.mass[i] * v.y;
            p[2] += s.mass[i] * v.z;
            solids += s.mass[i] / density_kg_m3;
        }
        let u = p.map(|q| q / m);
        let e: f64 = cell
            .iter()
            .map(|&(_, _, i)| {
                let v = s.kin[i].v;
                let c = [v.x - u[0], v.y - u[1], v.z - u[2]];
                s.mass[i] * (c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
            })
            .sum();
        energy += e;
        mass += m;
        let phi = solids / volume;
        phi_sum += phi * cell.len() as f64;
        particles += cell.len();
        if phi >= JAMMED_FRACTION {
            jammed += cell.len();
            continue;
        }
        let theta = e / (3.0 * m);
        // the cell's species: one per class present
        let species: Vec<(Species, f64)> = cell
            .chunk_by(|a, b| a.1 == b.1)
            .map(|run| {
                let i = run[0].2;
                let n = run.len() as f64;
                (
                    Species {
                        diameter_m: 2.0 * s.kin[i].radius,
                        number_density: n / volume,
                        mass_kg: s.mass[i],
                    },
                    n,
                )
            })
            .collect();
        let mix: Vec<Species> = species.iter().map(|(sp, _)| *sp).collect();
        for a in 0..mix.len() {
            for b in a..mix.len() {
                let (na, nb) = (species[a].1, species[b].1);
                let pairs = if a == b {
                    na * (na - 1.0) / 2.0
                } else {
                    na * nb
                };
                if pairs <= 0.0 {
                    continue;
                }
                // kT such that √(8 kT / (π m_ab)) = 4 √(θ / π)
                let m_ab = 1.0 / (1.0 / mix[a].mass_kg + 1.0 / mix[b].mass_kg);
                rate += collision_rate(&mix, a, b, 2.0 * theta * m_ab, pairs, volume);
            }
        }
    }
    let n = particles.max(1) as f64;
    KineticSample {
        theta_m2_s2: if mass > 0.0 {
            energy / (3.0 * mass)
        } else {
            0.0
        },
        solids_fraction: phi_sum / n,
        enskog_collisions_per_s: rate,
        jammed_fraction: jammed as f64 / n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bed::hard_sphere_step::Body;
    use crate::collision::{Contact, Vec3};
    use crate::theory::kinetic_theory::contact_value;

    const RHO: f64 = 2500.0;

    fn body(x: [f64; 3], v: [f64; 3], radius: f64) -> Body {
        Body {
            x: Vec3::new(x[0], x[1], x[2]),
            v: Vec3::new(v[0], v[1], v[2]),
            radius,
            mass: RHO * 4.0 / 3.0 * std::f64::consts::PI * radius.powi(3),
            class: 1,
        }
    }

    /// Two cells of 1 cm × 1 cm × 1 cm side by side.
    fn grid() -> GasGrid {
        GasGrid::pseudo3d(2, 1, 0.01, 0.01, 0.01)
    }

    fn spheres(bodies: &[Body]) -> HardSpheres {
        HardSpheres::new(
            Vec3::new(0.02, 0.01, 0.01),
            Contact::STUDY_TEXT,
            0.0,
            1000,
            bodies,
        )
    }

    /// Four spheres of one cell moving ±u along x or z on top of a common
    /// drift: θ = u²/3, whatever the drift (the cell's mean motion is no
    /// temperature); a cell of one sphere adds its mass and no temperature.
    #[test]
    fn the_temperature_is_the_fluctuation_about_the_cells_mean() {
        let (u, r) = (0.3, 5e-4);
        let drift = [1.7, 0.0, -0.4];
        let v = |dx: f64, dz: f64| [drift[0] + dx, drift[1], drift[2] + dz];
        let bodies = [
            body([0.002, 0.005, 0.002], v(u, 0.0), r),
            body([0.004, 0.005, 0.004], v(-u, 0.0), r),
            body([0.006, 0.005, 0.006], v(0.0, u), r),
            body([0.008, 0.005, 0.008], v(0.0, -u), r),
        ];
        let s = spheres(&bodies);
        let k = sample(&grid(), &s, RHO);
        // each sphere: |c|² = u², so Σ m |c|² / (3 Σ m) = u² / 3
        assert!((k.theta_m2_s2 - u * u / 3.0).abs() < 1e-15, "{k:?}");
        let mut with_lone = bodies.to_vec();
        with_lone.push(body([0.015, 0.005, 0.005], [9.0, 9.0, 9.0], r));
        let k5 = sample(&grid(), &spheres(&with_lone), RHO);
        assert!(
            (k5.theta_m2_s2 - u * u / 3.0 * 4.0 / 5.0).abs() < 1e-15,
            "{k5:?}"
        );
        assert_eq!(k5.jammed_fraction, 0.0);
    }

    /// One species in one cell: the predicted rate is Enskog's,
    /// χ π d² ḡ N (N − 1) / (2 V), with ḡ = 4 √(θ / π); the lone sphere of
    /// the other cell collides with nothing.
    #[test]
    fn one_species_gives_enskogs_rate() {
        let (u, r) = (0.2, 4e-4);
        let mut bodies = Vec::new();
        for k in 0..6 {
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            bodies.push(body(
                [0.001 + 0.0015 * k as f64, 0.005, 0.003],
                [sign * u, 0.0, 0.0],
                r,
            ));
        }
        bodies.push(body([0.015, 0.005, 0.005], [0.0; 3], r));
        let s = spheres(&bodies);
        let k = sample(&grid(), &s, RHO);
        let (n, volume, d) = (6.0, 1e-6, 2.0 * r);
        let theta = u * u / 3.0;
        let mix = [Species {
            diameter_m: d,
            number_density: n / volume,
            mass_kg: bodies[0].mass,
        }];
        let chi = contact_value(&mix, 0, 0);
        let want = chi
            * std::f64::consts::PI
            * d
            * d
            * 4.0
            * (theta / std::f64::consts::PI).sqrt()
            * n
            * (n - 1.0)
            / 2.0
            / volume;
        assert!(
            (k.enskog_collisions_per_s / want - 1.0).abs() < 1e-12,
            "{} against {want}",
            k.enskog_collisions_per_s
        );
        // θ over all seven: six of u², one of 0
        assert!((k.theta_m2_s2 - theta * 6.0 / 7.0).abs() < 1e-15);
        // solids fraction of a particle's cell, over the particles
        let vp = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
        let phi = (6.0 * (6.0 * vp / volume) + vp / volume) / 7.0;
        assert!((k.solids_fraction - phi).abs() < 1e-15);
    }

    /// A cell packed past [`JAMMED_FRACTION`] is left out of the rate and
    /// counted.
    #[test]
    fn a_jammed_cell_is_counted_not_predicted() {
        // 16 spheres of 1.2 mm radius on a 2 × 4 × 2 lattice, their centres
        // in a cell of 5 × 8 × 5 mm, one sphere alone in the next cell
        let grid = GasGrid::pseudo3d(2, 1, 0.005, 0.005, 0.008);
        let r = 1.2e-3;
        let mut bodies = Vec::new();
        for a in 0..2 {
            for b in 0..2 {
                for c in 0..4 {
                    bodies.push(body(
                        [
                            0.0012 + 0.0025 * a as f64,
                            0.0012 + 0.0025 * c as f64,
                            0.0012 + 0.0025 * b as f64,
                        ],
                        [0.1 * a as f64, 0.0, 0.0],
                        r,
                    ));
                }
            }
        }
        bodies.push(body([0.0075, 0.005, 0.0025], [0.0; 3], r));
        let s = HardSpheres::new(
            Vec3::new(0.01, 0.01, 0.005),
            Contact::STUDY_TEXT,
            0.0,
            1000,
            &bodies,
        );
        let k = sample(&grid, &s, RHO);
        // 16 spheres of 7.24 mm³ in a cell of 200 mm³: 0.58
        assert!((k.jammed_fraction - 16.0 / 17.0).abs() < 1e-15, "{k:?}");
        assert_eq!(k.enskog_collisions_per_s, 0.0);
    }
}
