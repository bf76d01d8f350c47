//! The one test at the study's real counts: the pseudo-3D N0 = 15000
//! aggregation scene, cut to two windows of 0.75 s after its 3 s start,
//! through the live loop (three processes), recorded and replayed. Each
//! window holds ~1e7 collisions and thousands of aggregation attempts: the
//! counts at which the coupler's K0 interval used to hang (statrs'
//! inverse beta). Its η is held to the committed catalogue row of the same
//! bed, its K0 to the aggregation probability, and the coupler's CPU to a
//! small share of its children's. Takes ~12 min of two cores.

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
    let (eta_lo, eta_hi) = committed_window_band();
    let p = short_scene_probability(&scene);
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
        // the bed's η: inside the committed catalogue row's scatter of a
        // window (the same bed without aggregation, statistics over 5–15 s)
        assert!(
            eta_lo < u.eta_per_s && u.eta_per_s < eta_hi,
            "window {}: η = {} 1/s outside the committed row's window band [{eta_lo:.1}, {eta_hi:.1}]",
            w.window,
            u.eta_per_s
        );
        // a collision merges with probability p at most (room refusals
        // take most attempts): K0 in (0, p]
        let fed = u.k0.at(u.t1_s);
        assert!(
            fed > 0.0 && fed <= p,
            "window {}: K0 = {fed:e}, p = {p}",
            w.window
        );
    }
    // the coupler's work beside the micro side's at the study's scale
    let summary = &rec.metadata["summary"];
    let cpu = |key: &str| -> f64 { summary[key].parse().unwrap() };
    let (coupler, children) = (cpu("coupler_cpu_s"), cpu("children_cpu_s"));
    eprintln!(
        "CPU: coupler {coupler:.2} s, micro-dpm and macro-pbe {children:.2} s ({:.2} %)",
        100.0 * coupler / children
    );
    assert!(
        coupler < COUPLER_CPU_SHARE * children,
        "the coupler took {coupler} s of CPU against its children's {children} s"
    );
    common::assert_replays_bit_for_bit(&mcap);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The coupler's CPU at most this share of its two children's (README).
const COUPLER_CPU_SHARE: f64 = 0.05;

/// The committed catalogue row of the same bed (no aggregation,
/// statistics over 5–15 s in 1 s windows): its mean η ± 3 standard
/// deviations of one window, the deviation from its batch-means 95 %
/// interval (half-width t₀.₉₇₅ σ/√n over n windows), 1/s.
fn committed_window_band() -> (f64, f64) {
    let path = repo().join("docs/results/study/pseudo3d/eta-table.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap();
    let row: Vec<&str> = lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .find(|r| r[col("scene")] == "pseudo3d-n15000-i10-equal-number")
        .expect("the committed row of pseudo3d-n15000-i10-equal-number");
    let num = |name: &str| -> f64 { row[col(name)].parse().unwrap() };
    let n = num("windows");
    assert_eq!(n, 10.0, "the row's windows");
    let t975_9 = 2.262;
    let sd = (num("eta_batch_hi") - num("eta_batch_lo")) / (2.0 * t975_9) * n.sqrt();
    let mean = 0.5 * (num("eta_batch_hi") + num("eta_batch_lo"));
    (mean - 3.0 * sd, mean + 3.0 * sd)
}

/// The short scene's aggregation probability.
fn short_scene_probability(scene: &std::path::Path) -> f64 {
    let text = std::fs::read_to_string(scene).unwrap();
    let s = schemas::scene::Scene::from_toml("study-short", &text).unwrap();
    s.bed.unwrap().aggregation_probability
}
