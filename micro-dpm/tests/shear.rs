//! The shear box against Smoluchowski's shear kernel: counted contact
//! onsets per class pair match (4/3) Γ (R_i + R_j)³ n_i n_j within 2 % with
//! ≥ 1e5 collisions, for three class pairs including same-class ones.
//! `cargo test -p micro-dpm shear` selects this; `micro-dpm theory shear`
//! runs it at any size.

use micro_dpm::theory::theory_checks::shear_box;

#[test]
#[ignore = "slow: ~25 s, a shear box run to its statistics"]
fn shear_box_collision_rates_match_smoluchowski() {
    // Positions uniform and independent (contacts do not move anything).
    // y and z never change, so the count's scatter is set by the number of
    // pairs within σ in (y, z), ~2.4e4 for each pair type here: ±0.65 %.
    let checks = shear_box(2500, 50.0, 1.0, 5);
    let total: u64 = checks.iter().map(|c| c.collisions).sum();
    for c in &checks {
        let rel = c.relative_error();
        eprintln!(
            "pair ({},{}): {} onsets vs (4/3)Γσ³ n_i n_j V t = {:.0} ({:+.2} %)",
            c.i,
            c.j,
            c.collisions,
            c.theory_per_s,
            100.0 * rel
        );
        assert!(
            rel.abs() < 0.02,
            "pair ({},{}) off by {:+.2} %",
            c.i,
            c.j,
            100.0 * rel
        );
    }
    assert_eq!(checks.len(), 3);
    assert!(total >= 100_000, "only {total} collisions");
}
