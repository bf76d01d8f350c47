//! The one test at the study's real counts: the pseudo-3D N0 = 15000
//! aggregation scene, cut to two windows of 0.75 s after its 3 s start,
//! through the live loop (three processes), recorded and replayed. Each
//! window holds ~1e7 collisions and thousands of aggregation attempts: the
//! counts at which the coupler's K0 interval used to hang (statrs'
//! inverse beta). Takes ~5 min of two cores.

use schemas::messages::{KernelUpdate, StatsWindow};
use schemas::reader::Recording;
use schemas::topics::{KERNEL, STATS};

mod common;
use common::{repo, scratch};

#[test]
#[ignore = "slow: ~12 min, the study bed through the live loop"]
fn the_study_aggregation_bed_runs_two_windows_through_the_live_loop() {
    let dir = scratch("study-scale");
    let text = std::fs::read_to_string(
        repo().join("scenes/pseudo3d-aggregation-n15000-i10-equal-number.toml"),
    )
    .unwrap();
    let scene = dir.join("study-short.toml");
    let short = text
        .replace("end_s = 30.0", "end_s = 4.5")
        .replace("window_s = 1.0", "window_s = 0.75");
    assert_ne!(short, text, "the scene's time keys moved");
    std::fs::write(&scene, short).unwrap();
    let out = dir.join("run");
    let started = std::time::Instant::now();
    common::live(&scene, &out, &format!("study-{}", std::process::id()));
    eprintln!(
        "study-scale live run: {:.0} s",
        started.elapsed().as_secs_f64()
    );
    let mcap = out.join("run.mcap");
    let rec = Recording::open(&mcap).unwrap();
    common::assert_gapless(&rec, "study scale");
    let windows: Vec<StatsWindow> = rec.payloads(STATS).unwrap();
    let updates: Vec<KernelUpdate> = rec.payloads(KERNEL).unwrap();
    assert_eq!((windows.len(), updates.len()), (2, 2));
    for (w, u) in windows.iter().zip(&updates) {
        let collisions: u64 = w.pairs.iter().map(|p| p.collisions).sum();
        let aggregations: u64 = w.pairs.iter().map(|p| p.aggregations).sum();
        let attempts: u64 = aggregations + w.pairs.iter().map(|p| p.refusals).sum::<u64>();
        eprintln!(
            "window {}: {collisions} collisions, {attempts} attempts, {aggregations} aggregations; η = {:.1} 1/s, K0 = {:.3e} in [{:.3e}, {:.3e}]",
            w.window, u.eta_per_s, u.k0.coefficients[0], u.k0_ci95.lo, u.k0_ci95.hi
        );
        // the study's scale: millions of collisions a window
        assert!(collisions > 2_000_000, "window {}: {collisions}", w.window);
        assert!(attempts > 100, "window {}: {attempts} attempts", w.window);
        // the interval is finite, ordered and holds the estimate
        let (k0, ci) = (u.k0.coefficients[0], u.k0_ci95);
        assert!(
            ci.lo.is_finite() && ci.hi.is_finite() && ci.lo <= k0 && k0 <= ci.hi,
            "{u:?}"
        );
        assert!(u.eta_ci95.lo < u.eta_per_s && u.eta_per_s < u.eta_ci95.hi);
    }
    common::assert_replays_bit_for_bit(&mcap);
    let _ = std::fs::remove_dir_all(&dir);
}
