//! Inside a long window: a well-mixed scene whose every window takes
//! seconds of sampling (η = 4e6 1/s, ~1e7 collisions a window). Ctrl-C
//! stops all three within the README's bound (0.5 s), with the micro
//! side's `interrupted` message recorded; a SIGKILLed coupler is noticed by
//! both peers within 0.5 s (PEER_CHECK twice, plus a check interval).

use std::io::Read;
use std::os::unix::process::CommandExt;
use std::process::Stdio;
use std::time::{Duration, Instant};

use schemas::messages::{Lifecycle, LifecycleEvent};
use schemas::reader::Recording;
use schemas::topics::MICRO_LIFECYCLE;

mod common;
use common::{repo, scratch};

fn long_window_scene(dir: &std::path::Path) -> std::path::PathBuf {
    let text = std::fs::read_to_string(repo().join("scenes/quickstart.toml")).unwrap();
    let scene = dir.join("long-windows.toml");
    std::fs::write(
        &scene,
        text.replace("eta_true_per_s = 400.0", "eta_true_per_s = 4.0e6")
            .replace("success_probability = 0.001", "success_probability = 1e-9"),
    )
    .unwrap();
    scene
}

/// Waits until the micro side is inside its first window (the coupler's
/// recording has the run description), then a little more.
fn wait_for_run(out: &std::path::Path, child: &mut std::process::Child) {
    let started = Instant::now();
    loop {
        assert!(child.try_wait().unwrap().is_none(), "the run ended early");
        if std::fs::metadata(out.join("scene.toml")).is_ok() {
            break;
        }
        assert!(started.elapsed() < Duration::from_secs(10), "no start");
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(800));
}

#[test]
fn ctrl_c_inside_a_long_window_stops_all_three_at_once() {
    let _alone = common::alone();
    let dir = scratch("long-window-int");
    let scene = long_window_scene(&dir);
    let out = dir.join("run");
    let run_id = format!("longint-{}", std::process::id());
    let mut child = common::live_command(&scene, &out, &run_id)
        .process_group(0)
        .spawn()
        .unwrap();
    wait_for_run(&out, &mut child);
    common::ctrl_c_group(&child);
    let (status, took) = common::wait_within(&mut child, Duration::from_secs(5), "after Ctrl-C");
    eprintln!("Ctrl-C inside a window: exit {status} after {took:?}");
    assert_eq!(status.code(), Some(130), "{status}");
    assert!(took < Duration::from_millis(500), "took {took:?}");
    let rec = Recording::open(&out.join("run.mcap")).unwrap();
    let lives: Vec<Lifecycle> = rec.payloads(MICRO_LIFECYCLE).unwrap();
    let last = lives.last().expect("micro lifecycle recorded");
    assert!(
        last.event == LifecycleEvent::Failed && last.reason.contains("interrupted"),
        "{last:?}"
    );
    // the window was cut short: the micro side was stopped inside it
    assert!(
        last.sim_time_s > 0.0 && last.sim_time_s < 0.5,
        "stopped at {} s",
        last.sim_time_s
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_coupler_killed_inside_a_long_window_is_noticed_at_once() {
    let _alone = common::alone();
    let dir = scratch("long-window-kill");
    let scene = long_window_scene(&dir);
    let out = dir.join("run");
    let run_id = format!("longkill-{}", std::process::id());
    let mut child = common::live_command(&scene, &out, &run_id)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_run(&out, &mut child);
    let children: Vec<u32> =
        std::fs::read_to_string(format!("/proc/{}/task/{}/children", child.id(), child.id()))
            .unwrap()
            .split_whitespace()
            .map(|p| p.parse().unwrap())
            .collect();
    assert_eq!(children.len(), 2, "{children:?}");
    child.kill().unwrap();
    let killed = Instant::now();
    let alive = |pid: u32| {
        std::fs::read_to_string(format!("/proc/{pid}/stat"))
            .map(|s| s.split_whitespace().nth(2).is_none_or(|st| st != "Z"))
            .unwrap_or(false)
    };
    while children.iter().any(|&p| alive(p)) {
        assert!(
            killed.elapsed() < Duration::from_secs(5),
            "peers still running 5 s after the coupler's death"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    let took = killed.elapsed();
    let _ = child.wait();
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    eprintln!("coupler killed inside a window: peers gone after {took:?}\n{err}");
    assert!(took < Duration::from_millis(500), "took {took:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The same inside a bed's long work: the mini bed with a 0.2 s warm-up
/// and one 0.4 s window (~3 s of wall time), Ctrl-C 1.5 s in: the bed is
/// asked after every flow step, so all three stop within 0.5 s (a bed used
/// to run its warm-up or window to the end first).
#[test]
fn ctrl_c_inside_a_bed_window_stops_all_three_at_once() {
    let _alone = common::alone();
    let dir = scratch("long-bed-window-int");
    let text = std::fs::read_to_string(repo().join("scenes/pseudo3d-mini.toml")).unwrap();
    let scene = dir.join("bed.toml");
    std::fs::write(
        &scene,
        text.replace("window_s = 0.1", "window_s = 0.4")
            .replace("aggregation_from_s = 0.3", "aggregation_from_s = 0.2"),
    )
    .unwrap();
    let out = dir.join("run");
    let mut child = common::live_command(&scene, &out, &format!("longbed-{}", std::process::id()))
        .process_group(0)
        .spawn()
        .unwrap();
    wait_for_run(&out, &mut child);
    std::thread::sleep(Duration::from_millis(700));
    common::ctrl_c_group(&child);
    let (status, took) = common::wait_within(&mut child, Duration::from_secs(10), "after Ctrl-C");
    eprintln!("Ctrl-C inside a bed window: exit {status} after {took:?}");
    assert_eq!(status.code(), Some(130), "{status}");
    assert!(took < Duration::from_millis(500), "took {took:?}");
    let rec = Recording::open(&out.join("run.mcap")).unwrap();
    let lives: Vec<Lifecycle> = rec.payloads(MICRO_LIFECYCLE).unwrap();
    let last = lives.last().expect("micro lifecycle recorded");
    assert!(last.reason.contains("interrupted"), "{last:?}");
    // stopped inside the warm-up [0, 0.2) or the window [0.2, 0.6): each
    // is one uninterrupted advance, which used to run to its end
    assert!(
        last.sim_time_s > 0.0 && last.sim_time_s < 0.6,
        "stopped at {} s",
        last.sim_time_s
    );
    let _ = std::fs::remove_dir_all(&dir);
}
