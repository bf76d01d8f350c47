//! `coupler accuracy` end to end: a reference run and variants of a bed
//! scene, each compared with the reference; a variant that breaks (here a
//! flow step the gas Courant check refuses) is reported in the JSON, and
//! the others still run; `--chart-from` draws the chart again from the
//! JSON.

use std::process::Command;

mod common;
use common::{bin, repo, run_ok as run, scratch};

#[test]
#[ignore = "slow: ~40 s, a reference run and its variants"]
fn speed_against_accuracy_runs_variants_and_reports_failures() {
    let dir = scratch("accuracy");
    run(Command::new(bin("coupler"))
        .arg("accuracy")
        .arg(repo().join("scenes/pseudo3d-mini.toml"))
        .args([
            "--reference-end",
            "0.3",
            "--statistics-from",
            "0.1",
            "--window",
            "0.025",
            "--end",
            "0.2",
        ])
        .args([
            "--variant",
            "bed.flow_step_s=5e-5",
            "--variant",
            "bed.flow_step_s=4e-3",
            "--out",
        ])
        .arg(&dir));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("accuracy.json")).unwrap()).unwrap();
    let rows = json.as_array().unwrap();
    let labels: Vec<&str> = rows.iter().map(|r| r["label"].as_str().unwrap()).collect();
    assert_eq!(
        labels,
        [
            "reference",
            "base",
            "bed.flow_step_s=5e-5",
            "bed.flow_step_s=4e-3"
        ]
    );
    let reference = &rows[0];
    assert_eq!(reference["reference"], true);
    assert_eq!(reference["relative_difference"].as_f64(), Some(0.0));
    let eta_ref = reference["eta_per_s"].as_f64().unwrap();
    let interval = |r: &serde_json::Value| [0, 1].map(|k| r["eta_batch_ci95"][k].as_f64().unwrap());
    let [ref_lo, ref_hi] = interval(reference);
    for r in &rows[..3] {
        let eta = r["eta_per_s"].as_f64().unwrap();
        // the same bed with its own step or a halved one: each run's
        // batch-means interval meets the reference's (a flow step that
        // moved η beyond the windows' scatter would part them)
        let [lo, hi] = interval(r);
        assert!(
            lo < ref_hi && hi > ref_lo,
            "{r}: misses [{ref_lo}, {ref_hi}]"
        );
        let d = r["relative_difference"].as_f64().unwrap();
        assert!((d - (eta / eta_ref - 1.0)).abs() < 1e-12, "{r}");
        assert!(r["wall_s"].as_f64().unwrap() > 0.0);
    }
    // the base and the variant count the same bed over 0.1–0.2 s
    assert_eq!(rows[1]["end_s"].as_f64(), Some(0.2));
    assert_eq!(reference["end_s"].as_f64(), Some(0.3));
    let failure = rows[3]["error"].as_str().unwrap();
    assert!(
        failure.contains("Courant") && failure.contains("bed.flow_step_s"),
        "{failure}"
    );
    let svg = std::fs::read_to_string(dir.join("accuracy.svg")).unwrap();
    // the key names every run whole, and the failure
    assert!(svg.contains("<svg") && svg.contains("bed.flow_step_s=5e-5"));
    assert!(
        svg.contains("bed.flow_step_s=4e-3: failed"),
        "the failed run in the key"
    );
    // drawn again from the JSON: the same chart
    let again = dir.join("again");
    let out = run(Command::new(bin("coupler"))
        .args(["accuracy", "--chart-from"])
        .arg(dir.join("accuracy.json"))
        .arg("--out")
        .arg(&again));
    assert!(String::from_utf8_lossy(&out.stdout).contains("accuracy.svg"));
    assert_eq!(
        std::fs::read_to_string(again.join("accuracy.svg")).unwrap(),
        svg
    );
}

/// A base that ends where the reference ends is the reference run, not a
/// second run of it: the same row, to the wall time.
#[test]
fn a_base_ending_with_the_reference_is_not_run_twice() {
    let dir = scratch("accuracy-same-end");
    run(Command::new(bin("coupler"))
        .arg("accuracy")
        .arg(repo().join("scenes/pseudo3d-mini.toml"))
        .args(["--reference-end", "0.2", "--end", "0.2"])
        .args(["--statistics-from", "0.1", "--window", "0.025"])
        .args(["--variant", "scene.seed=7", "--out"])
        .arg(&dir));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("accuracy.json")).unwrap()).unwrap();
    let rows = json.as_array().unwrap();
    assert_eq!(rows.len(), 3);
    let (reference, base, seed) = (&rows[0], &rows[1], &rows[2]);
    assert_eq!(base["label"], "base");
    for key in ["wall_s", "collisions", "eta_per_s", "end_s"] {
        assert_eq!(base[key], reference[key], "{key}");
    }
    // another seed is another run: other collisions, its own wall time
    assert_ne!(seed["collisions"], reference["collisions"]);
    assert_ne!(seed["wall_s"], reference["wall_s"]);
}
