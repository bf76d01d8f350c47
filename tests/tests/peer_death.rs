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

#[test]
fn a_killed_peer_is_noticed_named_and_recorded() {
    let dir = scratch("peer-death");
    let scene = dir.join("long.toml");
    let text = std::fs::read_to_string(repo().join("scenes/quickstart.toml")).unwrap();
    // a longer run, slowed down enough that a kill lands mid-run
    let long = text
        .replace("end_s = 6.0", "end_s = 200.0\ncheckpoint_every_s = 0.5")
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
        // and a few windows have gone by: the run's second checkpoint
        // boundary is complete (its own progress, not a wall-clock wait)
        common::wait_for(&format!("{victim}: boundary 2"), || {
            common::boundaries(&out).0.contains(&2)
        });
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
        let killed_ns = schemas::wall_clock_ns();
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
            // noticed in about 0.1 s (the README; measured 57–185 ms for
            // every process gone): the coupler's peer_lost within 0.5 s
            let noticed_s = lost.wall_time_ns.saturating_sub(killed_ns) as f64 * 1e-9;
            assert!(
                noticed_s < 0.5,
                "{victim} killed: the coupler noticed after {noticed_s:.3} s"
            );
            eprintln!("{victim} killed: the coupler noticed after {noticed_s:.3} s");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
