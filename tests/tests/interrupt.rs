//! Ctrl-C during `coupler live`, at 20 different moments of the run's own
//! progress: all three processes exit within 2 s, the recording is
//! finished and holds every message each process says it published, and
//! no iceoryx2 node or service of the run is left behind.

use std::os::unix::process::CommandExt;
use std::time::{Duration, Instant};

use schemas::bus::{run_nodes, run_services};
use schemas::messages::Lifecycle;
use schemas::reader::Recording;
use schemas::topics::{MACRO_LIFECYCLE, MICRO_LIFECYCLE};

mod common;
use common::{repo, scratch};

#[test]
fn ctrl_c_at_any_time_leaves_a_finished_recording_and_nothing_else() {
    let dir = scratch("interrupt");
    let scene = dir.join("long.toml");
    let text = std::fs::read_to_string(repo().join("scenes/quickstart.toml")).unwrap();
    // 400 windows of 0.5 s, a checkpoint at each: the moments below are
    // among the first 60 boundaries, so no run can end before its signal
    std::fs::write(
        &scene,
        text.replace("end_s = 6.0", "end_s = 200.0\ncheckpoint_every_s = 0.5")
            .replace(
                "success_probability = 0.001",
                "success_probability = 0.0002",
            )
            .replace("cells = 64", "cells = 300"),
    )
    .unwrap();
    assert!(
        std::fs::read_to_string(&scene)
            .unwrap()
            .contains("checkpoint_every_s = 0.5")
    );
    // each moment from the seed: as soon as the recording exists (the
    // processes starting up), once boundary k is complete (between
    // windows), or once boundary k + 1 is begun (a process writing it)
    let seed = common::seed("ctrl_c_at_any_time");
    let mut state = seed;
    let (mut times, mut counted) = (Vec::new(), 0);
    for rep in 0..20 {
        // 0: at the start, 1: after boundary k, 2: inside boundary k + 1
        let kind = common::next(&mut state) % 3;
        let k = 1 + (common::next(&mut state) % 60) as u32;
        let moment = match kind {
            0 => "at the start".to_owned(),
            1 => format!("after boundary {k}"),
            _ => format!("inside boundary {}", k + 1),
        };
        let run_id = format!("int-{}-{rep}", std::process::id());
        let out = dir.join(format!("r{rep}"));
        let mut child = common::live_command(&scene, &out, &run_id)
            .process_group(0)
            .spawn()
            .unwrap();
        common::wait_for(
            &format!("rep {rep}: {moment} (seed {seed})"),
            || match kind {
                0 => out.join("run.mcap").exists(),
                1 => common::boundaries(&out).0.contains(&k),
                _ => common::begun_after(&out, k),
            },
        );
        assert!(
            child.try_wait().unwrap().is_none(),
            "rep {rep} ({moment}, seed {seed}): the run ended before the signal"
        );
        // like a terminal's Ctrl-C: SIGINT to the whole process group
        // SAFETY: kill(2) on the process group we just created.
        unsafe {
            libc::kill(-(child.id() as libc::pid_t), libc::SIGINT);
        }
        let signalled = Instant::now();
        let status = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break s;
            }
            if signalled.elapsed() > Duration::from_secs(2) {
                let _ = child.kill();
                panic!("rep {rep} ({moment}): the coupler did not exit within 2 s of Ctrl-C");
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        let took = signalled.elapsed();
        assert_eq!(
            status.code(),
            Some(130),
            "rep {rep} ({moment}, seed {seed}): exit status {status}"
        );
        times.push(took);
        // the other two are gone with their nodes and the run's services
        let deadline = Instant::now() + Duration::from_secs(2) - took.min(Duration::from_secs(2));
        loop {
            let (nodes, services) = (run_nodes(&run_id), run_services(&run_id));
            if nodes.is_empty() && services.is_empty() {
                break;
            }
            assert!(
                Instant::now() < deadline,
                "rep {rep} ({moment}): left behind nodes {nodes:?} and services {services:?}"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        // the recording: finished, gapless, and everything each peer published
        let rec = Recording::open(&out.join("run.mcap"))
            .unwrap_or_else(|e| panic!("rep {rep} ({moment}): {e}"));
        common::assert_gapless(&rec, &format!("rep {rep}"));
        let counted_before = counted;
        for topic in [MICRO_LIFECYCLE, MACRO_LIFECYCLE] {
            let lives: Vec<Lifecycle> = rec.payloads(topic).unwrap();
            // (a peer stopped before it had published anything says only
            // `started`, with no counts)
            if let Some(last) = lives.last().filter(|l| !l.published.is_empty()) {
                counted += 1;
                for p in &last.published {
                    let recorded = rec.entries.iter().filter(|e| e.topic == p.topic).count() as u64;
                    let want = p.count + u64::from(p.topic == topic.name);
                    assert_eq!(
                        recorded, want,
                        "rep {rep} ({moment}): {} on {}",
                        last.process, p.topic
                    );
                }
            }
        }
        // past the start, both peers have published and their counts hold
        if kind != 0 {
            assert_eq!(
                counted - counted_before,
                2,
                "rep {rep} ({moment}, seed {seed}): a peer's counts were not checked"
            );
        }
        eprintln!(
            "rep {rep}: Ctrl-C {moment}, {status} in {took:?}, {} messages kept",
            rec.entries.len()
        );
    }
    // what README says: the coupler out within half a second at the
    // median (each within 2 s above, on a loaded 2-core machine)
    times.sort();
    let median = times[times.len() / 2];
    eprintln!(
        "Ctrl-C to exit: median {median:?}, slowest {:?}",
        times.last().unwrap()
    );
    assert!(median < Duration::from_millis(500), "median {median:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
