//! The micro model next to exact theory: problems paired with their
//! analytic collision rates, shared by the tests (small sizes) and
//! `micro-dpm theory` (any size).
//!
//! * [`shear_box`]: tracers on a linear shear u_x = Γ z pass through each
//!   other; contact onsets per class pair against Smoluchowski's
//!   (4/3) Γ (R_i + R_j)³ n_i n_j [T2.11] (half for a same-class pair).
//! * [`granular_gas`]: elastic smooth hard spheres of classes 1 and 2 with
//!   Maxwellian velocities in a periodic box; collisions per pair against
//!   kinetic theory χ_ij π σ_ij² sqrt(8kT/(π m_ij)) n_i n_j, χ_ij the Enskog
//!   contact value (Carnahan–Starling for the mixture), kT from the kinetic
//!   energy.

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use crate::collision::{Contact, Vec3};
use crate::theory::event_driven::PeriodicBox;
use crate::theory::kinetic_theory::{Species, collision_rate};
use crate::theory::shear_box::{ShearBox, Tracer};

/// One class pair: what was counted against what theory says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairCheck {
    pub i: u32,
    pub j: u32,
    pub collisions: u64,
    pub measured_per_s: f64,
    pub theory_per_s: f64,
}

impl PairCheck {
    /// measured / theory − 1.
    pub fn relative_error(&self) -> f64 {
        self.measured_per_s / self.theory_per_s - 1.0
    }

    /// One standard deviation of the relative error for Poisson counts.
    pub fn poisson_sigma(&self) -> f64 {
        1.0 / (self.collisions.max(1) as f64).sqrt()
    }

    /// The tolerance the check is held to: what the theory itself is good
    /// for (`model` relative: 0 for the shear box's exact onsets, ~1 % for
    /// kinetic theory with the BMCSL χ) plus three Poisson σ.
    pub fn tolerance(&self, model: f64) -> f64 {
        model + 3.0 * self.poisson_sigma()
    }

    /// Whether the measured rate is within [`PairCheck::tolerance`].
    pub fn passes(&self, model: f64) -> bool {
        self.relative_error().abs() <= self.tolerance(model)
    }
}

/// What the shear box's and the granular gas's theories are good for
/// (see [`PairCheck::tolerance`]).
pub const SHEAR_MODEL_TOLERANCE: f64 = 0.0;
pub const KINETIC_MODEL_TOLERANCE: f64 = 0.01;

/// The smallest grains' diameter and the density of both problems.
pub const D1_M: f64 = 1e-3;
pub const RHO_KG_M3: f64 = 2500.0;

/// Diameter of class `c` (volume c·V0), m.
fn diameter(c: u32) -> f64 {
    D1_M * (c as f64).cbrt()
}

/// The shear box: `n_per_class` tracers of classes 1 and 2 uniform in a
/// 2 cm cube with shear rate `gamma_per_s`, counted over `t_end_s`.
pub fn shear_box(n_per_class: usize, gamma_per_s: f64, t_end_s: f64, seed: u64) -> Vec<PairCheck> {
    shear_box_telling(n_per_class, gamma_per_s, t_end_s, seed, &mut |_| {})
}

/// [`shear_box`], telling `progress` the simulated time reached.
pub fn shear_box_telling(
    n_per_class: usize,
    gamma_per_s: f64,
    t_end_s: f64,
    seed: u64,
    progress: &mut dyn FnMut(f64),
) -> Vec<PairCheck> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let size = Vec3::new(0.02, 0.02, 0.02);
    let mut tracers = Vec::new();
    for class in [1u32, 2] {
        for _ in 0..n_per_class {
            let x0 = Vec3::new(
                rng.random::<f64>() * size.x,
                rng.random::<f64>() * size.y,
                rng.random::<f64>() * size.z,
            );
            tracers.push(Tracer {
                x0,
                radius: diameter(class) / 2.0,
                class,
            });
        }
    }
    let b = ShearBox {
        size_m: size,
        shear_rate_per_s: gamma_per_s,
        tracers,
    };
    let counts = b.count_onsets_telling(t_end_s, 1e-3, progress);
    let v = size.x * size.y * size.z;
    let n = n_per_class as f64;
    counts
        .iter()
        .map(|&(i, j, c)| {
            let sigma = (diameter(i) + diameter(j)) / 2.0;
            let pairs = if i == j { n * (n - 1.0) / 2.0 } else { n * n };
            PairCheck {
                i,
                j,
                collisions: c,
                measured_per_s: c as f64 / t_end_s,
                theory_per_s: 4.0 / 3.0 * gamma_per_s * sigma.powi(3) * pairs / v,
            }
        })
        .collect()
}

fn gaussian(rng: &mut Pcg64) -> f64 {
    // Box–Muller
    let (u, v): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random());
    (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
}

/// What the granular gas leaves besides the pair checks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GasRun {
    /// |E_end − E_start| / E_start: elastic collisions keep the energy.
    pub energy_drift: f64,
    /// Smallest gap at the end over the smallest diameter (negative: overlap).
    pub smallest_gap_over_d: f64,
    pub particles: usize,
    pub simulated_s: f64,
}

/// The granular gas's start: a simple-cubic lattice of `side`³ sites in a
/// cube of side `box_m` filled to solids fraction `phi`, classes 1 and 2
/// half each at random, Maxwellian velocities (kT = [`GAS_KT_J`]), zero
/// total momentum. Shared by the periodic box here and the tests that run
/// the bed's own engine on the same problem.
pub struct GasStart {
    pub box_m: f64,
    /// (position, velocity, radius, mass, class) of each sphere.
    pub spheres: Vec<(Vec3, Vec3, f64, f64, u32)>,
    /// Spheres of class 1 and of class 2.
    pub counts: [f64; 2],
}

/// kT of the granular gas's start, J (v_rms ~ 0.1 m/s).
pub const GAS_KT_J: f64 = 1e-9;

/// Mass of a class-`c` sphere, kg.
pub fn mass_kg(c: u32) -> f64 {
    RHO_KG_M3 * std::f64::consts::PI / 6.0 * diameter(c).powi(3)
}

/// The two species of a gas of `counts` spheres in `volume_m3`, for
/// [`collision_rate`].
pub fn species(counts: [f64; 2], volume_m3: f64) -> [Species; 2] {
    [1u32, 2].map(|c| Species {
        diameter_m: diameter(c),
        number_density: counts[c as usize - 1] / volume_m3,
        mass_kg: mass_kg(c),
    })
}

/// See [`GasStart`].
pub fn gas_start(phi: f64, side: usize, seed: u64) -> Result<GasStart, String> {
    let kt = GAS_KT_J;
    if !(phi > 0.0 && phi < 0.45) || side < 2 {
        return Err(format!(
            "solids fraction {phi} on a lattice of {side}³: the fraction must be in (0, 0.45) and the lattice at least 2 a side"
        ));
    }
    let mut rng = Pcg64::seed_from_u64(seed);
    let n = side * side * side;
    let mut classes: Vec<u32> = (0..n).map(|k| 1 + (k % 2) as u32).collect();
    for k in (1..n).rev() {
        classes.swap(k, rng.random_range(0..=k));
    }
    let solid: f64 = classes.iter().map(|&c| mass_kg(c) / RHO_KG_M3).sum();
    let box_side = (solid / phi).cbrt();
    let a = box_side / side as f64;
    if a <= diameter(2) {
        return Err(format!(
            "solids fraction {phi}: too dense for the starting lattice (spacing {a:.3e} m below a class-2 diameter); lower it"
        ));
    }
    let mut spheres = Vec::with_capacity(n);
    let mut p = Vec3::zeros();
    for (k, &c) in classes.iter().enumerate() {
        let (x, y, z) = (k / (side * side), (k / side) % side, k % side);
        let s = (kt / mass_kg(c)).sqrt();
        let v = Vec3::new(gaussian(&mut rng), gaussian(&mut rng), gaussian(&mut rng)) * s;
        p += v * mass_kg(c);
        let pos = Vec3::new(x as f64 + 0.5, y as f64 + 0.5, z as f64 + 0.5) * a;
        spheres.push((pos, v, diameter(c) / 2.0, mass_kg(c), c));
    }
    let total_mass: f64 = spheres.iter().map(|s| s.3).sum();
    for s in &mut spheres {
        s.1 -= p / total_mass;
    }
    let counts = [
        classes.iter().filter(|&&c| c == 1).count() as f64,
        classes.iter().filter(|&&c| c == 2).count() as f64,
    ];
    Ok(GasStart {
        box_m: box_side,
        spheres,
        counts,
    })
}

/// The granular gas at solids fraction `phi`: a simple-cubic lattice of
/// `side`³ sites ([`gas_start`]) in a periodic box, equilibrated over ~20 collisions per particle, then counted until
/// `collisions` collisions.
pub fn granular_gas(
    phi: f64,
    side: usize,
    seed: u64,
    collisions: u64,
) -> Result<(Vec<PairCheck>, GasRun), String> {
    let GasStart {
        box_m: box_side,
        spheres,
        counts,
    } = gas_start(phi, side, seed)?;
    let n = spheres.len();
    let elastic = Contact {
        restitution: 1.0,
        friction: 0.0,
        tangential_restitution: 0.0,
    };
    let volume = box_side.powi(3);
    let mut b = PeriodicBox::new(box_side, elastic, spheres);
    let e0 = b.kinetic_energy();
    let mut t = 0.0;
    while (b.collisions as f64) < 20.0 * n as f64 {
        t += 0.01;
        b.run_until(t, |_, _, _| {});
    }
    let t0 = t;
    let mut counted = [0u64; 3];
    while counted.iter().sum::<u64>() < collisions {
        t += 0.05;
        b.run_until(t, |b, i, j| {
            counted[(b.class[i] + b.class[j] - 2) as usize] += 1;
        });
    }
    let span = t - t0;
    // kT from the kinetic energy: 3/2 N kT (momentum is zero)
    let kt_measured = 2.0 * b.kinetic_energy() / (3.0 * n as f64);
    let mix = species(counts, volume);
    let (n1, n2) = (counts[0], counts[1]);
    let theory = [
        collision_rate(&mix, 0, 0, kt_measured, n1 * (n1 - 1.0) / 2.0, volume),
        collision_rate(&mix, 0, 1, kt_measured, n1 * n2, volume),
        collision_rate(&mix, 1, 1, kt_measured, n2 * (n2 - 1.0) / 2.0, volume),
    ];
    let pairs = [(1, 1), (1, 2), (2, 2)]
        .iter()
        .enumerate()
        .map(|(k, &(i, j))| PairCheck {
            i,
            j,
            collisions: counted[k],
            measured_per_s: counted[k] as f64 / span,
            theory_per_s: theory[k],
        })
        .collect();
    let run = GasRun {
        energy_drift: (b.kinetic_energy() - e0).abs() / e0,
        smallest_gap_over_d: b.smallest_gap() / D1_M,
        particles: n,
        simulated_s: span,
    };
    Ok((pairs, run))
}
