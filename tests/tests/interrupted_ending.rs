//! What an interrupted run says at its end, and after: Ctrl-C once a
//! checkpoint is complete ends with where it stopped, what the recording
//! holds and the `--resume` command (not a report suggestion for a run
//! with no windows); a fresh run into that folder is refused with the same
//! way on; the resume says where the bed goes on.

mod common;

use std::os::unix::process::CommandExt;
use std::process::{Command, Stdio};

use common::{bin, boundaries, repo, scratch, wait_for};

#[test]
fn an_interrupted_run_says_what_it_kept_and_how_to_go_on() {
    let dir = scratch("interrupted-ending");
    let scene = common::with_checkpoints(&repo().join("scenes/well-mixed.toml"), 1.0, &dir);
    let run = dir.join("run");
    let id = format!("ending-{}", std::process::id());
    let mut child = Command::new(bin("coupler"))
        .arg("live")
        .arg(&scene)
        .arg("--out")
        .arg(&run)
        .arg("--run-id")
        .arg(&id)
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .unwrap();
    // stopped once two boundaries are complete, long before the end (30)
    wait_for("two complete checkpoints", || {
        boundaries(&run).0.last().copied().unwrap_or(0) >= 2
    });
    assert!(child.try_wait().unwrap().is_none(), "the run ended first");
    common::ctrl_c_group(&child);
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    let d = run.display().to_string();
    for want in [
        "coupler: interrupted at t = ".to_owned(),
        "statistics windows".to_owned(),
        format!("the recording is finished and holds everything published until then: {d}"),
        format!("go on from its last checkpoint with `coupler live --resume {d}`"),
    ] {
        assert!(err.contains(&want), "the ending lacks {want:?}:\n{err}");
    }
    assert!(
        !err.contains("coupler report"),
        "an interrupted run is offered a report:\n{err}"
    );
    // the sim time is said without float noise (at most 6 decimals)
    let t = err
        .split("interrupted at t = ")
        .nth(1)
        .and_then(|r| r.split(" s").next())
        .unwrap();
    assert!(
        t.split('.').nth(1).is_none_or(|f| f.len() <= 6),
        "t = {t} s"
    );

    // a fresh run into the folder: refused, naming the way on
    let fresh = Command::new(bin("coupler"))
        .arg("live")
        .arg(&scene)
        .arg("--out")
        .arg(&run)
        .arg("--run-id")
        .arg(format!("{id}-fresh"))
        .output()
        .unwrap();
    let ferr = String::from_utf8_lossy(&fresh.stderr);
    assert_eq!(fresh.status.code(), Some(2), "{ferr}");
    assert!(
        ferr.contains("holds a run that did not finish")
            && ferr.contains(&format!("coupler live --resume {d}")),
        "{ferr}"
    );

    // the resume says where the bed (here the well-mixed sampler) goes on
    let resumed = Command::new(bin("coupler"))
        .arg("live")
        .arg("--resume")
        .arg(&run)
        .arg("--run-id")
        .arg(format!("{id}-resumed"))
        .output()
        .unwrap();
    let rerr = String::from_utf8_lossy(&resumed.stderr);
    assert!(resumed.status.success(), "{rerr}");
    let (done, _) = boundaries(&run);
    assert!(
        rerr.contains("from checkpoint w0")
            && rerr.contains("(the bed at t = ")
            && rerr.contains("statistics windows done)"),
        "{rerr} ({done:?})"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
