//! `coupler play`: a recording published back onto the bus drives an
//! unchanged `macro-pbe run` to the same snapshots as `macro-pbe replay`,
//! at the requested rate, and seeking (`--start`) and `--end` work.

use std::process::{Command, Stdio};
use std::time::Instant;

mod common;
use common::{bin, live, repo, scratch};

fn play_into_macro(
    mcap: &std::path::Path,
    scene: &std::path::Path,
    id: &str,
    extra: &[&str],
) -> (std::process::Output, f64) {
    let mut macro_pbe = Command::new(bin("macro-pbe"))
        .arg("run")
        .arg(scene)
        .args(["--run-id", id])
        .stdin(Stdio::null())
        .spawn()
        .unwrap();
    let t = Instant::now();
    let out = Command::new(bin("coupler"))
        .arg("play")
        .arg(mcap)
        .args(["--run-id", id])
        .args(extra)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let wall = t.elapsed().as_secs_f64();
    let status = macro_pbe.wait().unwrap();
    assert!(status.success(), "macro-pbe: {status}");
    (out, wall)
}

#[test]
fn play_drives_a_live_macro_pbe_to_the_recorded_snapshots() {
    let dir = scratch("play");
    let pid = std::process::id();
    live(
        &repo().join("scenes/quickstart.toml"),
        &dir,
        &format!("e2e-rec-{pid}"),
    );
    let mcap = dir.join("run.mcap");
    let scene = dir.join("scene.toml");

    // the quickstart: 6 s of sim time, 12 windows; at 10× ≥ 0.6 s of wall
    let (out, wall) = play_into_macro(
        &mcap,
        &scene,
        &format!("e2e-play-{pid}"),
        &["--rate", "10", "--expect-identical"],
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("answered 12 snapshots (12 compared") && text.contains("max_abs_diff = 0e0"),
        "{text}"
    );
    // and from above: paced at 1× (the rate ignored) it would take 6 s
    assert!((0.6..3.0).contains(&wall), "played 6 s at 10× in {wall} s");

    // the same as the PBE replayed alone
    common::assert_replays_bit_for_bit(&mcap);

    // only the first 3 s: the macro side stops after the 6 windows played
    let (out, _) = play_into_macro(
        &mcap,
        &scene,
        &format!("e2e-play3-{pid}"),
        &["--rate", "100", "--end", "3", "--expect-identical"],
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("answered 6 snapshots (6 compared"), "{text}");

    // a seek: the updates before 4 s go out at once, the pacing begins
    // there, and the macro side still answers every window identically
    let (out, wall) = play_into_macro(
        &mcap,
        &scene,
        &format!("e2e-play-seek-{pid}"),
        &["--rate", "2", "--start", "4", "--expect-identical"],
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{text}\n{err}");
    assert!(
        text.contains("answered 12 snapshots (12 compared"),
        "{text}"
    );
    assert!(
        err.contains("seeking: the 7 kernel updates before 4 s go out at once"),
        "{err}"
    );
    // 4 s to 6 s at 2×: at least 1 s of pacing
    assert!(wall >= 1.0, "paced 2 s of sim time at 2× in {wall} s");

    // a recording split in segments plays from its folder as one
    let split = dir.join("split");
    common::run_ok(
        common::live_command(
            &repo().join("scenes/quickstart.toml"),
            &split,
            &format!("e2e-rec-split-{pid}"),
        )
        .args(["--split-duration", "2"]),
    );
    assert!(schemas::recording::segments(&split).len() >= 3);
    let (out, _) = play_into_macro(
        &split,
        &split.join("scene.toml"),
        &format!("e2e-play-split-{pid}"),
        &["--rate", "100", "--expect-identical"],
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success()
            && text.contains("answered 12 snapshots (12 compared")
            && text.contains("max_abs_diff = 0e0"),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );

    // a rate of 0 is refused with the option named
    let out = Command::new(bin("coupler"))
        .arg("play")
        .arg(&mcap)
        .args(["--run-id", "never", "--rate", "0"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--rate"));
    // and a start at or after the end, or before 0 s
    for (args, says) in [
        (
            vec!["--start", "3", "--end", "2"],
            "--start 3 is not before --end 2",
        ),
        (vec!["--start=-1"], "--start -1: give a sim time ≥ 0 s"),
    ] {
        let out = Command::new(bin("coupler"))
            .arg("play")
            .arg(&mcap)
            .args(["--run-id", "never"])
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(says), "{err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
