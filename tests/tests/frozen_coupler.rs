//! A coupler frozen (SIGSTOP) while the mini bed runs:
//!
//! * to the bed's end: micro-dpm finishes without the coupler's
//!   acknowledgement and says so (exit 1); once thawed, the coupler finds
//!   that the micro side's windows never arrived, says which, finishes the
//!   recording and exits non-zero instead of waiting for good; macro-pbe
//!   stops too;
//! * mid-run, with more windows than the bus holds: micro-dpm gives up on
//!   the frozen subscriber (its 5 s backpressure limit) and dies; once
//!   thawed, the coupler names the statistics windows that are not in the
//!   recording, by number and time.

use std::io::Read;
use std::path::Path;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use schemas::reader::Recording;

mod common;
use common::{repo, scratch};

/// The pid of the coupler's micro-dpm child, once it is started.
fn micro_pid(coupler: &Child) -> String {
    let started = Instant::now();
    loop {
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "micro-dpm never ran"
        );
        let children =
            std::fs::read_to_string(format!("/proc/{0}/task/{0}/children", coupler.id()))
                .unwrap_or_default();
        let found = children.split_whitespace().find(|pid| {
            std::fs::read_to_string(format!("/proc/{pid}/cmdline"))
                .is_ok_and(|c| c.contains("micro-dpm"))
        });
        if let Some(pid) = found {
            return pid.to_owned();
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// CPU seconds `pid` has used (infinite once it is gone).
fn cpu_s(pid: &str) -> f64 {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).map_or(f64::INFINITY, |s| {
        let f: Vec<&str> = s
            .rsplit(')')
            .next()
            .unwrap_or("")
            .split_whitespace()
            .collect();
        let ticks: f64 = f[11].parse::<f64>().unwrap_or(0.0) + f[12].parse::<f64>().unwrap_or(0.0);
        ticks / 100.0
    })
}

/// Whether `pid` has exited (a zombie of its stopped parent, or gone).
fn exited(pid: &str) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).map_or(true, |s| {
        s.rsplit(')').next().unwrap_or("").split_whitespace().next() == Some("Z")
    })
}

/// Runs `scene` under `coupler live`, freezes the coupler once micro-dpm
/// has used 0.5 s of CPU (past the start-up handshake), keeps it frozen
/// until micro-dpm has exited, thaws it; returns whether it succeeded and
/// its stderr.
fn freeze_until_micro_exits(scene: &Path, out: &Path, run_id: &str) -> (bool, String) {
    let mut coupler = common::live_command(scene, out, run_id)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let micro = micro_pid(&coupler);
    let started = Instant::now();
    while cpu_s(&micro) < 0.5 {
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "micro-dpm never got going"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    // SAFETY: kill(2) on our child.
    unsafe { libc::kill(coupler.id() as libc::pid_t, libc::SIGSTOP) };
    let frozen = Instant::now();
    while !exited(&micro) {
        assert!(
            frozen.elapsed() < Duration::from_secs(120),
            "micro-dpm never finished"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // SAFETY: kill(2) on our child.
    unsafe { libc::kill(coupler.id() as libc::pid_t, libc::SIGCONT) };
    let (status, took) =
        common::wait_within(&mut coupler, Duration::from_secs(20), "the thawed coupler");
    let mut err = String::new();
    coupler
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    eprintln!("thawed coupler: {status} after {took:?}\n{err}");
    (status.success(), err)
}

#[test]
fn a_frozen_coupler_finishes_saying_what_never_arrived() {
    let dir = scratch("frozen");
    let out = dir.join("run");
    let run_id = format!("frozen-{}", std::process::id());
    let (ok, err) =
        freeze_until_micro_exits(&repo().join("scenes/pseudo3d-mini.toml"), &out, &run_id);
    assert!(!ok, "the thawed coupler succeeded:\n{err}");
    assert!(
        err.contains("micro-dpm: the coupler did not acknowledge"),
        "micro-dpm did not say its end went unacknowledged:\n{err}"
    );
    // the micro side's samples that the frozen recorder never mapped are
    // gone with it: the coupler names them, topic by topic; only when none
    // were lost does it name the micro side's failed exit alone
    let rec = Recording::open(&out.join("run.mcap")).unwrap();
    if err.contains("never arrived") {
        assert!(
            err.contains("coupler: the run failed: micro-dpm exited, but")
                && err.contains("on /micro/stats"),
            "the lost messages are not named topic by topic:\n{err}"
        );
    } else {
        assert!(
            err.contains("coupler: the run failed: micro-dpm"),
            "the coupler did not say what happened:\n{err}"
        );
        // then nothing was lost: the recording holds all micro-dpm says
        // it published
        let lives: Vec<schemas::messages::Lifecycle> =
            rec.payloads(schemas::topics::MICRO_LIFECYCLE).unwrap();
        let last = lives.last().expect("micro-dpm's lifecycle");
        for p in last
            .published
            .iter()
            .filter(|p| !p.topic.ends_with("/lifecycle"))
        {
            let recorded = rec.entries.iter().filter(|e| e.topic == p.topic).count() as u64;
            assert_eq!(
                recorded,
                p.count,
                "{} lost on {} and not named:\n{err}",
                p.count - recorded.min(p.count),
                p.topic
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_coupler_frozen_mid_run_names_the_windows_the_recording_lacks() {
    let dir = scratch("frozen-mid");
    // 400 windows of 1 ms: more than the bus holds for a frozen reader, so
    // micro-dpm blocks and gives up long before its end
    let scene = dir.join("mini-many-windows.toml");
    let text = std::fs::read_to_string(repo().join("scenes/pseudo3d-mini.toml")).unwrap();
    assert!(text.contains("window_s = 0.1\n"));
    std::fs::write(
        &scene,
        text.replacen("window_s = 0.1\n", "window_s = 0.001\n", 1),
    )
    .unwrap();
    let out = dir.join("run");
    let run_id = format!("frozen-mid-{}", std::process::id());
    let (ok, err) = freeze_until_micro_exits(&scene, &out, &run_id);
    assert!(!ok, "the thawed coupler succeeded:\n{err}");
    assert!(
        err.contains("micro-dpm: /micro/") && err.contains("took nothing for 5 s"),
        "micro-dpm did not say it gave up on the frozen coupler:\n{err}"
    );
    // "N of 400 statistics windows arrived: windows N–399 (t = a–0.600 s)
    // are not in the recording", N the windows the recording holds
    let rec = Recording::open(&out.join("run.mcap")).unwrap();
    let recorded = rec
        .entries
        .iter()
        .filter(|e| e.topic == schemas::topics::STATS.name)
        .count();
    assert!(recorded < 400, "all {recorded} windows recorded:\n{err}");
    let from_s = 0.2 + recorded as f64 * 0.001;
    let said = "coupler: the run failed: micro-dpm died (exit status: ";
    assert!(
        err.contains(said),
        "the coupler did not name the death:\n{err}"
    );
    let lacking = format!(
        "; {recorded} of 400 statistics windows arrived: windows {recorded}–399 (t = {from_s:.3}–0.600 s) are not in the recording"
    );
    assert!(
        err.contains(&lacking),
        "the coupler did not name what the recording lacks ({lacking:?}):\n{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
