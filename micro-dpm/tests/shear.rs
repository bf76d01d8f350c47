//! The shear box against Smoluchowski's shear kernel: counted contact
//! onsets per class pair match (4/3) Γ (R_i + R_j)³ n_i n_j within 2 % with
//! ≥ 1e5 collisions, for three class pairs including same-class ones.
//! `cargo test -p micro-dpm shear` selects this.

use micro_dpm::collision::Vec3;
use micro_dpm::shear_box::{ShearBox, Tracer};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

#[test]
fn shear_box_collision_rates_match_smoluchowski() {
    let mut rng = Pcg64::seed_from_u64(5);
    let size = Vec3::new(0.02, 0.02, 0.02);
    let (r1, r2) = (0.5e-3, 0.5e-3 * 2f64.cbrt());
    let n_per_class = 2500;
    // Positions uniform and independent (contacts do not move anything).
    // y and z never change, so the count's scatter is set by the number of
    // pairs within σ in (y, z), ~2.4e4 for each pair type here: ±0.65 %.
    let mut tracers = Vec::new();
    for (class, r) in [(1u32, r1), (2, r2)] {
        for _ in 0..n_per_class {
            let x0 = Vec3::new(
                rng.random::<f64>() * size.x,
                rng.random::<f64>() * size.y,
                rng.random::<f64>() * size.z,
            );
            tracers.push(Tracer {
                x0,
                radius: r,
                class,
            });
        }
    }
    let gamma = 50.0; // 1/s
    let b = ShearBox {
        size_m: size,
        shear_rate_per_s: gamma,
        tracers,
    };
    let t_end = 1.0;
    let counts = b.count_onsets(t_end, 1e-3);
    let v = size.x * size.y * size.z;
    let n = n_per_class as f64;
    let total: u64 = counts.iter().map(|c| c.2).sum();
    for (i, j, c) in &counts {
        let (ri, rj) = if *i == 1 {
            (r1, if *j == 1 { r1 } else { r2 })
        } else {
            (r2, r2)
        };
        let pairs = if i == j { n * (n - 1.0) / 2.0 } else { n * n };
        let expected = 4.0 / 3.0 * gamma * (ri + rj).powi(3) * pairs / v * t_end;
        let rel = *c as f64 / expected - 1.0;
        eprintln!(
            "pair ({i},{j}): {c} onsets vs (4/3)Γσ³ n_i n_j V t = {expected:.0} ({:+.2} %)",
            100.0 * rel
        );
        assert!(
            rel.abs() < 0.02,
            "pair ({i},{j}) off by {:+.2} %",
            100.0 * rel
        );
    }
    assert_eq!(counts.len(), 3);
    assert!(total >= 100_000, "only {total} collisions");
}
