//! A coupler frozen (SIGSTOP) while the mini bed runs to its end:
//! micro-dpm finishes without the coupler's acknowledgement and says so
//! (exit 1); once thawed, the coupler finds that the micro side's windows
//! never arrived, says which, finishes the recording and exits non-zero
//! instead of waiting for good; macro-pbe stops too.

use std::io::Read;
use std::process::Stdio;
use std::time::{Duration, Instant};

use schemas::reader::Recording;

mod common;
use common::{repo, scratch};

#[test]
fn a_frozen_coupler_finishes_saying_what_never_arrived() {
    let dir = scratch("frozen");
    let out = dir.join("run");
    let run_id = format!("frozen-{}", std::process::id());
    let mut coupler =
        common::live_command(&repo().join("scenes/pseudo3d-mini.toml"), &out, &run_id)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
    // frozen once the bed is simulating (micro-dpm has used 0.5 s of CPU:
    // past the start-up handshake), well before its end (~4 s)
    let started = Instant::now();
    let micro = loop {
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
            break pid.to_owned();
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let cpu_s = || {
        std::fs::read_to_string(format!("/proc/{micro}/stat")).map_or(f64::INFINITY, |s| {
            let f: Vec<&str> = s
                .rsplit(')')
                .next()
                .unwrap_or("")
                .split_whitespace()
                .collect();
            let ticks: f64 =
                f[11].parse::<f64>().unwrap_or(0.0) + f[12].parse::<f64>().unwrap_or(0.0);
            ticks / 100.0
        })
    };
    while cpu_s() < 0.5 {
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "micro-dpm never got going"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    // SAFETY: kill(2) on our child.
    unsafe { libc::kill(coupler.id() as libc::pid_t, libc::SIGSTOP) };
    // frozen until the micro side has run to its end and given up on the
    // acknowledgement (its process a zombie of the stopped coupler)
    let frozen = Instant::now();
    let exited = || {
        std::fs::read_to_string(format!("/proc/{micro}/stat")).map_or(true, |s| {
            s.rsplit(')').next().unwrap_or("").split_whitespace().next() == Some("Z")
        })
    };
    while !exited() {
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
    assert!(!status.success(), "{status}");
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
