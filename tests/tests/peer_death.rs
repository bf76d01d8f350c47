//! A peer dies (SIGKILL), each of the three in turn: the others notice
//! within 2 s (iceoryx2's dead-node detection), the survivors stop with a
//! message that says who died, and the recording is finished (or, when the
//! recorder itself was killed, recoverable).

use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use schemas::messages::{Lifecycle, LifecycleEvent};
use schemas::reader::Recording;
use schemas::topics::{COUPLER_LIFECYCLE, STATS};

mod common;
use common::{bin, repo, run_ok, scratch};

/// Pids of the live processes started with `--run-id run_id`, by program name.
fn processes(run_id: &str) -> Vec<(u32, String)> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(cmd) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmd
            .split(|&b| b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        if args
            .windows(2)
            .any(|w| w[0] == "--run-id" && w[1] == run_id)
        {
            let name = args[0].rsplit('/').next().unwrap_or("").to_owned();
            found.push((pid, name));
        }
    }
    found
}

/// CPU time (user + system) process `pid` has used so far, s (0 if gone).
fn cpu_s(pid: u32) -> f64 {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return 0.0;
    };
    // the fields after the command name (which may hold spaces) in parentheses
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11).and_then(|v| v.parse().ok()).unwrap_or(0.0)
        + f.get(12).and_then(|v| v.parse().ok()).unwrap_or(0.0);
    // SAFETY: sysconf(3) has no preconditions.
    ticks / unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64
}

#[test]
fn a_killed_peer_is_noticed_named_and_recorded() {
    let dir = scratch("peer-death");
    let scene = dir.join("long.toml");
    let text = std::fs::read_to_string(repo().join("scenes/quickstart.toml")).unwrap();
    // a longer run, slowed down enough that a kill lands mid-run
    let long = text
        .replace("end_s = 6.0", "end_s = 200.0")
        .replace(
            "success_probability = 0.001",
            "success_probability = 0.00002",
        )
        .replace("cells = 64", "cells = 300");
    std::fs::write(&scene, long).unwrap();
    for victim in ["micro-dpm", "macro-pbe", "coupler"] {
        let run_id = format!("kill-{}-{victim}", std::process::id());
        let out = dir.join(victim);
        let mut coupler = common::live_command(&scene, &out, &run_id)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // wait until all three run and some windows have gone by
        let started = Instant::now();
        while processes(&run_id).len() < 3 {
            assert!(
                started.elapsed() < Duration::from_secs(10),
                "{victim}: the three did not start"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        std::thread::sleep(Duration::from_millis(300));
        let pid = processes(&run_id)
            .into_iter()
            .find(|(_, n)| n == victim)
            .unwrap()
            .0;
        // SAFETY: kill(2) on a pid of this test's run.
        unsafe {
            libc::kill(pid as libc::pid_t, libc::SIGKILL);
        }
        let killed = Instant::now();
        // every survivor is gone within 2 s
        while !processes(&run_id).is_empty() {
            assert!(
                killed.elapsed() < Duration::from_millis(2500),
                "{victim} killed: survivors still running after 2 s: {:?}",
                processes(&run_id)
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        let took = killed.elapsed();
        let status = coupler.wait().unwrap();
        let mut err = String::new();
        coupler
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut err)
            .unwrap();
        eprintln!("{victim} killed: all gone in {took:?}; coupler {status}");
        assert!(
            !status.success(),
            "{victim}: the coupler must exit non-zero"
        );
        let mcap = out.join("run.mcap");
        if victim == "coupler" {
            // the survivors said what happened
            for survivor in ["micro-dpm", "macro-pbe"] {
                assert!(
                    err.contains(&format!("{survivor}: coupler died")),
                    "{survivor} did not say the coupler died:\n{err}"
                );
            }
            // the recorder's file is recoverable
            let fixed = out.join("fixed.mcap");
            run_ok(
                Command::new(bin("coupler"))
                    .arg("recover")
                    .arg(&mcap)
                    .arg("--out")
                    .arg(&fixed),
            );
            let rec = Recording::open(&fixed).unwrap();
            assert!(
                !rec.messages(STATS).unwrap().is_empty(),
                "nothing recovered"
            );
        } else {
            assert!(
                err.contains(&format!("{victim} died")),
                "the coupler did not name {victim}:\n{err}"
            );
            let rec = Recording::open(&mcap).unwrap();
            let lives: Vec<Lifecycle> = rec.payloads(COUPLER_LIFECYCLE).unwrap();
            let lost = lives
                .iter()
                .find(|l| l.event == LifecycleEvent::PeerLost)
                .unwrap_or_else(|| panic!("no peer_lost lifecycle message: {lives:?}"));
            assert!(
                lost.reason.contains(victim) && lost.reason.contains("sim time"),
                "{}",
                lost.reason
            );
            assert!(lives.iter().any(|l| l.event == LifecycleEvent::Failed));
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A coupler stopped (SIGSTOP) while the micro side finishes: micro-dpm
/// gives up waiting for the acknowledgement of its last messages and
/// exits; once the coupler goes on (SIGCONT) it fails the run naming what
/// never arrived, topic by topic, not only micro-dpm's exit status. The
/// freeze lasts until micro-dpm has exited, whatever the machine's speed.
#[test]
fn a_frozen_coupler_names_what_never_arrived() {
    let dir = scratch("frozen-coupler");
    let out = dir.join("run");
    let run_id = format!("frozen-{}", std::process::id());
    // the mini bed over 1.2 s: ~10 s of micro-dpm's CPU
    let scene = dir.join("mini.toml");
    let text = std::fs::read_to_string(repo().join("scenes/pseudo3d-mini.toml")).unwrap();
    assert!(text.contains("end_s = 0.6"));
    std::fs::write(&scene, text.replace("end_s = 0.6", "end_s = 1.2")).unwrap();
    let mut coupler = common::live_command(&scene, &out, &run_id)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // the moment from micro-dpm's own progress: once it has spent 1 s of
    // CPU on the bed, the run is under way (the start-up handshake is
    // done) and far from its end
    common::wait_for("micro-dpm under way", || {
        processes(&run_id)
            .iter()
            .find(|(_, n)| n == "micro-dpm")
            .is_some_and(|&(pid, _)| cpu_s(pid) >= 1.0)
    });
    // SAFETY: kill(2) on the coupler this test started.
    unsafe {
        libc::kill(coupler.id() as libc::pid_t, libc::SIGSTOP);
    }
    common::wait_for("micro-dpm giving up on the stopped coupler", || {
        !processes(&run_id).iter().any(|(_, n)| n == "micro-dpm")
    });
    // SAFETY: as above.
    unsafe {
        libc::kill(coupler.id() as libc::pid_t, libc::SIGCONT);
    }
    let status = coupler.wait().unwrap();
    let mut err = String::new();
    coupler
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert!(!status.success(), "{status}\n{err}");
    assert!(
        err.contains("micro-dpm: the coupler did not acknowledge"),
        "micro-dpm did not say why it stopped:\n{err}"
    );
    assert!(
        err.contains("coupler: the run failed: micro-dpm exited, but")
            && err.contains("on /micro/stats")
            && err.contains("never arrived"),
        "the lost messages are not named:\n{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
