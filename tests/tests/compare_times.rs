//! `coupler compare` pairs snapshots by time, not by index: recordings with
//! other window lengths are compared where their times meet (and it says
//! so), and recordings with no time in common are refused.

use std::process::Command;

mod common;
use common::{bin, live, repo, scratch};

#[test]
fn compare_pairs_by_time_and_refuses_disjoint_runs() {
    let dir = scratch("compare-times");
    let text = std::fs::read_to_string(repo().join("scenes/quickstart.toml")).unwrap();
    let run = |name: &str, edit: &dyn Fn(&str) -> String| {
        let scene = dir.join(format!("{name}.toml"));
        std::fs::write(&scene, edit(&text)).unwrap();
        let out = dir.join(name);
        live(&scene, &out, &format!("cmp-{name}-{}", std::process::id()));
        out.join("run.mcap")
    };
    let half = run("half", &|t| t.to_owned());
    let quarter = run("quarter", &|t| {
        t.replace("window_s = 0.5", "window_s = 0.25")
    });
    let shifted = run("shifted", &|t| {
        t.replace("statistics_from_s = 0.0", "statistics_from_s = 0.1")
            .replace("aggregation_from_s = 1.0", "aggregation_from_s = 1.1")
            .replace("end_s = 6.0", "end_s = 6.1")
    });
    // 12 windows of 0.5 s against 24 of 0.25 s: the 12 common times
    let out = Command::new(bin("coupler"))
        .arg("compare")
        .arg(&half)
        .arg(&quarter)
        .arg("--out")
        .arg(dir.join("cmp1"))
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("compared the 12 snapshots at times both have"),
        "{stderr}"
    );
    assert!(stdout.contains("over 12 snapshots"), "{stdout}");
    // every printed row is a time both runs have: 0.5, 1.0, … 6.0
    for line in stdout
        .lines()
        .skip(1)
        .filter(|l| l.trim_start().starts_with(char::is_numeric))
    {
        let t: f64 = line.split_whitespace().nth(1).unwrap().parse().unwrap();
        assert!(
            (t / 0.5 - (t / 0.5).round()).abs() < 1e-9,
            "row at t = {t}: {line}"
        );
    }
    // no time in common: refused
    let out = Command::new(bin("coupler"))
        .arg("compare")
        .arg(&half)
        .arg(&shifted)
        .arg("--out")
        .arg(dir.join("cmp2"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("no snapshot at a common time"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}
