//! The granular-gas scene against kinetic theory: elastic, smooth hard
//! spheres of two sizes (classes 1 and 2, volumes V0 and 2V0) with
//! Maxwellian velocities in a periodic box. The collision rate of each class
//! pair must match χ_ij π σ_ij² sqrt(8kT/(π m_ij)) n_i n_j within 3 % at three
//! solids fractions. `cargo test -p micro-dpm kinetic` selects these.

use micro_dpm::collision::{Contact, Vec3};
use micro_dpm::event_driven::PeriodicBox;
use micro_dpm::kinetic_theory::{Species, collision_rate};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

const D1: f64 = 1e-3;
const RHO: f64 = 2500.0;

fn gaussian(rng: &mut Pcg64) -> f64 {
    // Box–Muller
    let (u, v): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random());
    (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
}

/// A simple-cubic lattice of `side`³ sites at solids fraction `phi`, half of
/// class 1 and half of class 2 at random, Maxwellian velocities at kT, zero
/// total momentum.
fn gas(side: usize, phi: f64, kt: f64, seed: u64) -> (PeriodicBox, [usize; 2], f64) {
    let mut rng = Pcg64::seed_from_u64(seed);
    let n = side * side * side;
    let d2 = D1 * 2f64.cbrt();
    let mut classes: Vec<u32> = (0..n).map(|k| 1 + (k % 2) as u32).collect();
    for k in (1..n).rev() {
        classes.swap(k, rng.random_range(0..=k));
    }
    let solid: f64 = classes
        .iter()
        .map(|&c| c as f64 * std::f64::consts::PI / 6.0 * D1.powi(3))
        .sum();
    let box_side = (solid / phi).cbrt();
    let a = box_side / side as f64;
    assert!(a > d2, "the lattice must not overlap at φ = {phi}");
    let mut spheres = Vec::with_capacity(n);
    let mut p = Vec3::zeros();
    for (k, &c) in classes.iter().enumerate() {
        let (x, y, z) = (k / (side * side), (k / side) % side, k % side);
        let d = if c == 1 { D1 } else { d2 };
        let m = RHO * std::f64::consts::PI / 6.0 * d * d * d;
        let s = (kt / m).sqrt();
        let v = Vec3::new(gaussian(&mut rng), gaussian(&mut rng), gaussian(&mut rng)) * s;
        p += v * m;
        let pos = Vec3::new(x as f64 + 0.5, y as f64 + 0.5, z as f64 + 0.5) * a;
        spheres.push((pos, v, d / 2.0, m, c));
    }
    let total_mass: f64 = spheres.iter().map(|s| s.3).sum();
    for s in &mut spheres {
        s.1 -= p / total_mass;
    }
    let counts = [
        classes.iter().filter(|&&c| c == 1).count(),
        classes.iter().filter(|&&c| c == 2).count(),
    ];
    let elastic = Contact {
        restitution: 1.0,
        friction: 0.0,
        tangential_restitution: 0.0,
    };
    (
        PeriodicBox::new(box_side, elastic, spheres),
        counts,
        box_side.powi(3),
    )
}

fn check(phi: f64, side: usize, seed: u64) {
    let kt = 1e-9; // J: v_rms ~ 0.1 m/s for these grains
    let (mut b, counts, volume) = gas(side, phi, kt, seed);
    let e0 = b.kinetic_energy();
    // equilibrate: ~20 collisions per particle
    let n = b.len() as f64;
    let mut t = 0.0;
    while (b.collisions as f64) < 20.0 * n {
        t += 0.01;
        b.run_until(t, |_, _, _| {});
    }
    let t0 = t;
    let mut counted = [0u64; 3];
    let dt = 0.05;
    while counted.iter().sum::<u64>() < 300_000 {
        t += dt;
        b.run_until(t, |b, i, j| {
            let k = (b.class[i] + b.class[j] - 2) as usize;
            counted[k] += 1;
        });
    }
    let span = t - t0;
    assert!(
        (b.kinetic_energy() - e0).abs() < 1e-9 * e0,
        "elastic collisions must keep energy"
    );
    assert!(
        b.smallest_gap() > -1e-9 * D1,
        "overlap {:e}",
        b.smallest_gap()
    );
    // kT from the kinetic energy: 3/2 N kT (momentum is zero)
    let kt_measured = 2.0 * b.kinetic_energy() / (3.0 * n);
    let d2 = D1 * 2f64.cbrt();
    let mix = [
        Species {
            diameter_m: D1,
            number_density: counts[0] as f64 / volume,
            mass_kg: RHO * std::f64::consts::PI / 6.0 * D1.powi(3),
        },
        Species {
            diameter_m: d2,
            number_density: counts[1] as f64 / volume,
            mass_kg: RHO * std::f64::consts::PI / 6.0 * d2.powi(3),
        },
    ];
    let (n1, n2) = (counts[0] as f64, counts[1] as f64);
    let expected = [
        collision_rate(&mix, 0, 0, kt_measured, n1 * (n1 - 1.0) / 2.0, volume),
        collision_rate(&mix, 0, 1, kt_measured, n1 * n2, volume),
        collision_rate(&mix, 1, 1, kt_measured, n2 * (n2 - 1.0) / 2.0, volume),
    ];
    for (k, name) in ["(1,1)", "(1,2)", "(2,2)"].iter().enumerate() {
        let measured = counted[k] as f64 / span;
        let rel = measured / expected[k] - 1.0;
        eprintln!(
            "φ = {phi}: pair {name}: {} collisions, {measured:.1}/s vs kinetic theory {:.1}/s ({:+.2} %)",
            counted[k],
            expected[k],
            100.0 * rel
        );
        assert!(
            rel.abs() < 0.03,
            "φ = {phi}, pair {name}: {:+.2} % off",
            100.0 * rel
        );
    }
}

#[test]
fn kinetic_collision_rates_at_solids_fraction_0_05() {
    check(0.05, 12, 1);
}

#[test]
fn kinetic_collision_rates_at_solids_fraction_0_15() {
    check(0.15, 12, 2);
}

#[test]
fn kinetic_collision_rates_at_solids_fraction_0_30() {
    check(0.30, 12, 3);
}
