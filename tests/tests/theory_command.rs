//! `micro-dpm theory`: each class pair's rate against theory with its
//! tolerance and a verdict, a last line that says pass, and JSON that
//! carries the same.

use std::process::Command;

mod common;
use common::bin;

#[test]
fn the_theory_command_gives_each_pair_a_verdict_and_passes() {
    let out = Command::new(bin("micro-dpm"))
        .args(["theory", "shear", "--per-class", "400", "--end", "0.4"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let pairs: Vec<&str> = text
        .lines()
        .filter(|l| l.contains(" collisions "))
        .collect();
    assert_eq!(pairs.len(), 3, "{text}");
    assert!(pairs.iter().all(|l| l.ends_with(": pass)")), "{text}");
    assert!(
        text.lines()
            .last()
            .unwrap()
            .starts_with("theory: all 3 class pairs within their tolerance"),
        "{text}"
    );

    // the older name of the flag still works, and means the same
    let old = Command::new(bin("micro-dpm"))
        .args(["theory", "shear", "--per-class", "400", "--time", "0.4"])
        .output()
        .unwrap();
    let strip_wall = |t: &str| {
        t.lines()
            .filter(|l| !l.ends_with(" s wall"))
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert_eq!(
        strip_wall(&String::from_utf8_lossy(&old.stdout)),
        strip_wall(&text)
    );

    let out = Command::new(bin("micro-dpm"))
        .args([
            "theory",
            "shear",
            "--per-class",
            "400",
            "--end",
            "0.4",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    let rows: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 3);
    for r in &rows {
        let (rel, tol) = (
            r["relative_error"].as_f64().unwrap(),
            r["tolerance"].as_f64().unwrap(),
        );
        // three Poisson σ (the shear box's onsets are exact theory)
        assert!((tol - 3.0 * r["poisson_sigma"].as_f64().unwrap()).abs() < 1e-4);
        assert_eq!(r["pass"], rel.abs() <= tol);
        assert_eq!(r["pass"], true, "{r}");
    }
}
