//! Minimum fluidization: for a monodisperse bed, the inflow velocity at
//! which the pressure drop levels off at the bed's weight lies within 15 %
//! of the Ergun-based minimum fluidization velocity [docs/model.md §2.1],
//! over three packings.
//! `cargo test -p micro-dpm umf` selects this.
//!
//! The bed (tests/data/umf.toml) settles at a low inflow, then the inflow
//! is raised step by step. The packed branch ΔP = aU + bU² is fitted to
//! the points below 0.9 of the weight; where it reaches the weight is the
//! simulated U_mf. Ergun's U_mf solves Ergun's equation at the weight with
//! the packed bed's own porosity (from twice its mean particle height).
//! Well above U_mf (0.9 m/s) the time-averaged pressure drop must sit on
//! the plateau, the weight over the cross-section.

mod common;
use micro_dpm::bed::{Bed, BedParams};
use schemas::scene::Scene;

/// The test bed, placed with the scene's seed plus `seed_offset`.
fn bed(seed_offset: u64) -> Bed {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/umf.toml");
    let mut scene = Scene::from_toml("umf", &std::fs::read_to_string(&path).unwrap()).unwrap();
    scene.scene.seed += seed_offset;
    Bed::new(BedParams::from_scene(&scene).unwrap()).unwrap()
}

/// Mean pressure drop over `steps` flow steps after `settle` steps at
/// inflow `u`, and the bed's porosity from twice its mean particle height.
fn hold(bed: &mut Bed, u: f64, settle: u64, steps: u64) -> (f64, f64) {
    bed.gas.inflow_m_s = u;
    for _ in 0..settle {
        bed.flow_step(false).unwrap();
    }
    let (mut dp, mut z) = (0.0, 0.0);
    for _ in 0..steps {
        bed.flow_step(false).unwrap();
        dp += bed.gas.bottom_pressure();
        let s = &bed.spheres;
        z += (0..s.len()).map(|i| s.kin[i].x.z).sum::<f64>() / s.len() as f64;
    }
    let height = 2.0 * z / steps as f64;
    let size = bed.params.size;
    let solids: f64 = bed.spheres.mass.iter().sum::<f64>() / bed.params.density_kg_m3;
    (dp / steps as f64, 1.0 - solids / (size.x * size.y * height))
}

/// Ergun's U_mf: 150 μ U (1−ε)²/(ε³d²) + 1.75 ρ U² (1−ε)/(ε³d) = (1−ε)(ρ_p − ρ)g.
fn ergun_umf(eps: f64, d: f64, mu: f64, rho: f64, rho_p: f64, g: f64) -> f64 {
    let a = 150.0 * mu * (1.0 - eps).powi(2) / (eps.powi(3) * d * d);
    let b = 1.75 * rho * (1.0 - eps) / (eps.powi(3) * d);
    let c = (1.0 - eps) * (rho_p - rho) * g;
    (-a + (a * a + 4.0 * b * c).sqrt()) / (2.0 * b)
}

/// One packing (seed offset `k`): the simulated U_mf over Ergun's, less
/// one, and the plateau's pressure drop over the weight, less one.
fn umf_deviation(k: u64) -> (f64, f64) {
    let mut b = bed(k);
    let weight = b.weight_per_area_pa();
    hold(&mut b, 0.05, 2000, 1); // settle
    let mut packed = Vec::new();
    let mut eps_mf = 0.0;
    for u in [0.25, 0.4, 0.5, 0.6] {
        let (dp, eps) = hold(&mut b, u, 200, 300);
        eprintln!(
            "seed +{k}: U = {u:.2} m/s: ΔP = {dp:.1} Pa ({:.3} of the weight), ε = {eps:.3}",
            dp / weight
        );
        if dp < 0.9 * weight {
            packed.push((u, dp));
            eps_mf = eps;
        }
    }
    // fluidized: the narrow bed slugs, so the plateau is averaged over 0.3 s
    let (plateau, eps) = hold(&mut b, 0.9, 1000, 3000);
    eprintln!(
        "seed +{k}: U = 0.90 m/s: ΔP = {plateau:.1} Pa ({:.3} of the weight), ε = {eps:.3}",
        plateau / weight
    );
    assert!(packed.len() >= 3, "too few packed points: {packed:?}");
    // least squares of ΔP = aU + bU² over the packed points
    let (mut s22, mut s23, mut s33, mut s2y, mut s3y) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &(u, y) in &packed {
        s22 += u * u;
        s23 += u * u * u;
        s33 += u.powi(4);
        s2y += u * y;
        s3y += u * u * y;
    }
    let det = s22 * s33 - s23 * s23;
    let (a, bq) = ((s2y * s33 - s3y * s23) / det, (s22 * s3y - s23 * s2y) / det);
    let simulated = (-a + (a * a + 4.0 * bq * weight).sqrt()) / (2.0 * bq);
    let p = &b.params;
    let d = (6.0 * p.v0_m3 / std::f64::consts::PI).cbrt();
    let ergun = ergun_umf(
        eps_mf,
        d,
        p.gas.viscosity_pa_s,
        p.gas.density_kg_m3,
        p.density_kg_m3,
        p.gravity_m_s2,
    );
    eprintln!(
        "seed +{k}: U_mf simulated {simulated:.3} m/s, Ergun {ergun:.3} m/s at ε_mf = {eps_mf:.3} ({:+.1} %); weight {weight:.1} Pa",
        100.0 * (simulated / ergun - 1.0)
    );
    (simulated / ergun - 1.0, plateau / weight - 1.0)
}

/// Three packings (seeds), side by side. The simulated U_mf sits 5 % below
/// Ergun's (measured −5.26, −4.85, −4.89 %: −5.00 % ± 0.13 %; the walls of a
/// 1.5 × 0.5 cm bed loosen the packing next to them, which Ergun's equation
/// at the bed's mean porosity does not see); the test guards the drag's
/// inertial term, whose slip in the study's form moved U_mf by +27 %. So
/// the ensemble mean ± 2 standard errors must lie within 15 % of Ergun's,
/// half-way (in ratio) between the offset and that error. Above U_mf the
/// pressure drop carries the bed and no more: the plateau within 8 % of
/// the weight (the walls and the slugs' remaining scatter take a few per
/// cent), for the mean ± 2 standard errors too (measured +1.01 % ± 0.20 %).
/// The packings scatter far less than either tolerance: what sets them is
/// the offset and the error guarded, not the noise.
#[test]
#[ignore = "slow: ~335 s, a sweep of inflows, each a bed simulated"]
fn umf_pressure_drop_levels_off_at_the_ergun_minimum_fluidization_velocity() {
    let runs: Vec<(f64, f64)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..3).map(|k| s.spawn(move || umf_deviation(k))).collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let umf: Vec<f64> = runs.iter().map(|r| r.0).collect();
    let plateau: Vec<f64> = runs.iter().map(|r| r.1).collect();
    for (what, xs, tolerance) in [
        ("U_mf against Ergun's", &umf, 0.15),
        ("the plateau against the weight", &plateau, 0.08),
    ] {
        common::assert_ensemble_within(what, xs, tolerance, "");
    }
}
