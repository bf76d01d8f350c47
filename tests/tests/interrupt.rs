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

/// The quickstart scene made long: 400 windows of 0.5 s, a checkpoint at
/// each. The moments the tests pick are among the first 60 boundaries, so
/// no run can end before its signal.
fn long_scene(dir: &std::path::Path) -> std::path::PathBuf {
    let scene = dir.join("long.toml");
    let text = std::fs::read_to_string(repo().join("scenes/quickstart.toml")).unwrap();
    std::fs::create_dir_all(dir).unwrap();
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
    scene
}

/// The two tests time their exits: one at a time, not beside each other.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[test]
fn ctrl_c_at_any_time_leaves_a_finished_recording_and_nothing_else() {
    let _alone = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("interrupt");
    let scene = long_scene(&dir);
    // each moment from the seed: as soon as the recording exists (the
    // processes starting up), once boundary k is complete (between
    // windows), or once boundary k + 1 is begun (a process writing it)
    let seed = common::seed("ctrl_c_at_any_time");
    let mut state = seed;
    let mut times = Vec::new();
    for rep in 0..20 {
        // 0: at the start, 1: after boundary k, 2: inside boundary k + 1
        let kind = common::next(&mut state) % 3;
        let k = 1 + (common::next(&mut state) % 60) as u32;
        times.push(interrupt_once(
            &scene,
            &dir,
            rep,
            kind,
            k,
            (libc::SIGINT, Target::Group),
            seed,
        ));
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

/// SIGTERM (a job scheduler's stop, `kill PID`) stops the three as
/// Ctrl-C does: to the whole group and to the coupler alone, at a moment
/// of each kind from the run's progress.
#[test]
fn sigterm_stops_the_three_like_ctrl_c() {
    let _alone = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("sigterm");
    let scene = long_scene(&dir);
    let seed = common::seed("sigterm_stops_the_three");
    let mut state = seed;
    let mut rep = 0;
    for target in [Target::Group, Target::Coupler] {
        for kind in 0..3 {
            let k = 1 + (common::next(&mut state) % 30) as u32;
            interrupt_once(&scene, &dir, rep, kind, k, (libc::SIGTERM, target), seed);
            rep += 1;
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Where a signal goes: the whole process group (a terminal's Ctrl-C, a
/// job scheduler's SIGTERM) or the coupler alone (`kill PID`).
#[derive(Clone, Copy, Debug)]
enum Target {
    Group,
    Coupler,
}

/// One run of `scene` into `dir/r{rep}`, sent `signal` at the moment
/// `kind` (0: the recording exists, 1: boundary k complete, 2: boundary
/// k + 1 begun): the coupler exits 130 within 2 s, the peers are gone
/// with their nodes and the run's services within 2 s, and the
/// recording is finished, gapless and holds everything each peer says it
/// published (both, past the start). Returns the coupler's exit time.
fn interrupt_once(
    scene: &std::path::Path,
    dir: &std::path::Path,
    rep: u32,
    kind: u64,
    k: u32,
    (signal, target): (libc::c_int, Target),
    seed: u64,
) -> Duration {
    let moment = match kind {
        0 => "at the start".to_owned(),
        1 => format!("after boundary {k}"),
        _ => format!("inside boundary {}", k + 1),
    };
    let moment = format!("{moment}, signal {signal} to {target:?}");
    let mut counted = 0;
    // the two tests share this process: the run id names the test's folder
    let tag = dir.file_name().unwrap().to_string_lossy();
    let run_id = format!("int-{}-{tag}-{rep}", std::process::id());
    let out = dir.join(format!("r{rep}"));
    let mut child = common::live_command(scene, &out, &run_id)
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
    let pid = child.id() as libc::pid_t;
    // SAFETY: kill(2) on the process group we just created, or on
    // its leader, the coupler.
    unsafe {
        match target {
            Target::Group => libc::kill(-pid, signal),
            Target::Coupler => libc::kill(pid, signal),
        };
    }
    let signalled = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if signalled.elapsed() > Duration::from_secs(2) {
            let _ = child.kill();
            panic!("rep {rep} ({moment}): the coupler did not exit within 2 s of the signal");
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let took = signalled.elapsed();
    assert_eq!(
        status.code(),
        Some(130),
        "rep {rep} ({moment}, seed {seed}): exit status {status}"
    );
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
            counted, 2,
            "rep {rep} ({moment}, seed {seed}): a peer's counts were not checked"
        );
    }
    eprintln!(
        "rep {rep}: {moment}, {status} in {took:?}, {} messages kept",
        rec.entries.len()
    );
    took
}
