//! A run's folder of segments is read as one recording only when it is
//! one: a missing segment with others after it, a segment copied in twice
//! and a segment of another run are each named and refused; `coupler
//! recover` takes every segment it can, those after a missing or damaged
//! one included, says which it could not, and never overwrites a file.

mod common;

use std::path::Path;
use std::process::Command;

use common::{bin, live_command, repo, run_ok, scratch};
use schemas::recording::segment_path;

/// `coupler info DIR`: (success, stderr).
fn info(dir: &Path) -> (bool, String) {
    let out = Command::new(bin("coupler"))
        .arg("info")
        .arg(dir)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A copy of the folder `from` (its segments and scene) at `to`.
fn copy_run(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.path().is_file() {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}

#[test]
fn a_folder_with_a_missing_duplicated_or_foreign_segment_is_refused_by_name() {
    let dir = scratch("segments");
    let run = dir.join("run");
    // the well-mixed scene's 30 s in segments of 5 s: six of them
    run_ok(
        live_command(
            &repo().join("scenes/well-mixed.toml"),
            &run,
            &format!("segments-{}", std::process::id()),
        )
        .args(["--split-duration", "5"]),
    );
    let n = schemas::recording::segments(&run).len();
    assert!(n >= 5, "{n} segments");
    let (ok, err) = info(&run);
    assert!(ok, "the whole folder reads: {err}");

    // one missing in the middle
    let missing = dir.join("missing");
    copy_run(&run, &missing);
    std::fs::remove_file(segment_path(&missing, 2)).unwrap();
    let (ok, err) = info(&missing);
    assert!(!ok, "a folder with run.2.mcap missing was read");
    assert!(
        err.contains("run.2.mcap is missing") && err.contains("run.3.mcap follows it"),
        "{err}"
    );

    // one copied in twice
    let twice = dir.join("twice");
    copy_run(&run, &twice);
    std::fs::copy(segment_path(&run, 1), segment_path(&twice, 2)).unwrap();
    let (ok, err) = info(&twice);
    assert!(!ok, "a folder with run.1.mcap twice was read");
    assert!(
        err.contains("run.2.mcap") && err.contains("duplicated"),
        "{err}"
    );

    // one of another run (the quickstart's)
    let quick = dir.join("quick");
    run_ok(&mut live_command(
        &repo().join("scenes/quickstart.toml"),
        &quick,
        &format!("segments-q-{}", std::process::id()),
    ));
    let foreign = dir.join("foreign");
    copy_run(&run, &foreign);
    std::fs::copy(quick.join("run.mcap"), segment_path(&foreign, 3)).unwrap();
    let (ok, err) = info(&foreign);
    assert!(!ok, "a folder with another run's segment was read");
    assert!(
        err.contains("run.3.mcap") && err.contains("another run"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn recover_takes_every_segment_it_can_and_overwrites_nothing() {
    let dir = scratch("recover-gap");
    let run = dir.join("run");
    run_ok(
        live_command(
            &repo().join("scenes/well-mixed.toml"),
            &run,
            &format!("recover-gap-{}", std::process::id()),
        )
        .args(["--split-duration", "5"]),
    );
    let n = schemas::recording::segments(&run).len();
    assert!(n >= 5, "{n} segments");
    // run.2 emptied (a killed writer's), run.3 gone
    std::fs::write(segment_path(&run, 2), b"").unwrap();
    std::fs::remove_file(segment_path(&run, 3)).unwrap();
    let out = dir.join("recovered");
    let o = Command::new(bin("coupler"))
        .arg("recover")
        .arg(&run)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "a gap must fail the recovery");
    assert!(
        err.contains("run.2.mcap") && err.contains("run.3.mcap (missing)"),
        "{err}"
    );
    // every other segment is there, the ones after the gap included
    for k in (0..n).filter(|k| ![2, 3].contains(k)) {
        let f = segment_path(&out, k);
        assert!(f.is_file(), "{} not recovered", f.display());
        schemas::reader::Recording::open(&f).unwrap();
    }

    // a file recovered onto an existing recording: refused, untouched
    let existing = segment_path(&run, 0);
    let before = std::fs::read(&existing).unwrap();
    let o = Command::new(bin("coupler"))
        .arg("recover")
        .arg(segment_path(&run, 1))
        .arg("--out")
        .arg(&existing)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success(),
        "recover overwrote {}",
        existing.display()
    );
    assert!(err.contains("is never overwritten"), "{err}");
    assert_eq!(std::fs::read(&existing).unwrap(), before);
    let _ = std::fs::remove_dir_all(&dir);
}
