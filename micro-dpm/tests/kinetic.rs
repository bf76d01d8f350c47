//! The granular-gas scene against kinetic theory: elastic, smooth hard
//! spheres of two sizes (classes 1 and 2, volumes V0 and 2V0) with
//! Maxwellian velocities in a periodic box. The collision rate of each class
//! pair must match χ_ij π σ_ij² sqrt(8kT/(π m_ij)) n_i n_j at three solids
//! fractions to the tolerance README states and `micro-dpm theory kinetic`
//! holds: 1 % (what the theory with the BMCSL χ is good for) plus three
//! Poisson σ of the count. `cargo test -p micro-dpm kinetic` selects these;
//! `micro-dpm theory kinetic` runs them at any size.

use micro_dpm::theory::theory_checks::{KINETIC_MODEL_TOLERANCE, granular_gas};

fn check(phi: f64, side: usize, seed: u64) {
    let (pairs, run) = granular_gas(phi, side, seed, 300_000).unwrap();
    assert!(
        run.energy_drift < 1e-9,
        "elastic collisions must keep energy"
    );
    assert!(
        run.smallest_gap_over_d > -1e-9,
        "overlap {:e} d",
        run.smallest_gap_over_d
    );
    for c in &pairs {
        let rel = c.relative_error();
        eprintln!(
            "φ = {phi}: pair ({},{}): {} collisions, {:.1}/s vs kinetic theory {:.1}/s ({:+.2} %)",
            c.i,
            c.j,
            c.collisions,
            c.measured_per_s,
            c.theory_per_s,
            100.0 * rel
        );
        assert!(
            c.passes(KINETIC_MODEL_TOLERANCE),
            "φ = {phi}, pair ({},{}): {:+.2} % off, beyond {:.2} %",
            c.i,
            c.j,
            100.0 * rel,
            100.0 * c.tolerance(KINETIC_MODEL_TOLERANCE)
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
