//! Ctrl-C during `coupler live`, at 20 different times: all three processes
//! exit within 2 s, the recording is finished and holds every message each
//! process says it published, and no iceoryx2 node or service of the run
//! is left behind.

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
    std::fs::write(
        &scene,
        text.replace("end_s = 6.0", "end_s = 40.0")
            .replace(
                "success_probability = 0.001",
                "success_probability = 0.0002",
            )
            .replace("cells = 64", "cells = 300"),
    )
    .unwrap();
    // deterministic "random" delays between 20 and 670 ms (the run takes ~0.8 s)
    let mut x: u64 = 0x9e3779b97f4a7c15;
    let (mut times, mut interrupted, mut counted) = (Vec::new(), 0, 0);
    for rep in 0..20 {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let delay = Duration::from_millis(20 + (x >> 33) % 650);
        let run_id = format!("int-{}-{rep}", std::process::id());
        let out = dir.join(format!("r{rep}"));
        let mut child = common::live_command(&scene, &out, &run_id)
            .process_group(0)
            .spawn()
            .unwrap();
        std::thread::sleep(delay);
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
                panic!("rep {rep} ({delay:?}): the coupler did not exit within 2 s of Ctrl-C");
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        let took = signalled.elapsed();
        assert!(
            matches!(status.code(), Some(130) | Some(0)),
            "rep {rep} ({delay:?}): exit status {status}"
        );
        // a run that finished before the signal says nothing of Ctrl-C
        if status.code() == Some(130) {
            interrupted += 1;
            times.push(took);
        }
        // the other two are gone with their nodes and the run's services
        let deadline = Instant::now() + Duration::from_secs(2) - took.min(Duration::from_secs(2));
        loop {
            let (nodes, services) = (run_nodes(&run_id), run_services(&run_id));
            if nodes.is_empty() && services.is_empty() {
                break;
            }
            assert!(
                Instant::now() < deadline,
                "rep {rep} ({delay:?}): left behind nodes {nodes:?} and services {services:?}"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        // the recording: finished, gapless, and everything each peer published
        let rec = Recording::open(&out.join("run.mcap"))
            .unwrap_or_else(|e| panic!("rep {rep} ({delay:?}): {e}"));
        common::assert_gapless(&rec, &format!("rep {rep}"));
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
                        "rep {rep} ({delay:?}): {} on {}",
                        last.process, p.topic
                    );
                }
            }
        }
        eprintln!(
            "rep {rep}: Ctrl-C after {delay:?}, exit {status} in {took:?}, {} messages kept",
            rec.entries.len()
        );
    }
    // what README says: most runs really interrupted, their peers' counts
    // checked, and the coupler out within half a second at the median
    // (each within 2 s above, on a loaded 2-core machine)
    assert!(
        interrupted >= 15,
        "only {interrupted} of 20 runs were interrupted"
    );
    assert!(
        counted >= 24,
        "only {counted} of 40 peers' counts were checked"
    );
    times.sort();
    let median = times[times.len() / 2];
    eprintln!(
        "Ctrl-C to exit: median {median:?}, slowest {:?}",
        times.last().unwrap()
    );
    assert!(median < Duration::from_millis(500), "median {median:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
