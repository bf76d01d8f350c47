//! A run killed outright (SIGKILL to its whole process group: no chance to
//! clean up) and resumed with `coupler live --resume DIR` records exactly
//! what an uninterrupted run records, message by message, except the
//! wall-clock fields; a checkpoint cut short while being written is never
//! used; the readers take the split recording as one.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::Duration;

use common::{
    begun_after, bin, boundaries, kill_points, live, next, run_ok, scratch, seed, wait_for,
    with_checkpoints,
};
use schemas::checkpoint;
use schemas::reader::Recording;

/// The boundary a resumed recording says it went on from (`w000012`).
fn resumed_from(rec: &Recording) -> String {
    rec.metadata
        .get("run")
        .and_then(|m| m.get("resumed_from"))
        .cloned()
        .unwrap_or_default()
}

/// Kills `child`'s group once the boundary after `at` windows (or a later
/// one) of `run` is complete; it must still be running then.
fn kill_after_boundary(child: &mut Child, run: &Path, at: u32, what: &str) {
    wait_for("the chosen complete checkpoint", || {
        boundaries(run).0.last().copied().unwrap_or(0) >= at
    });
    assert!(
        child.try_wait().unwrap().is_none(),
        "{what}: the run ended before the kill"
    );
    kill_group(child);
}

fn spawn_in_group(mut cmd: Command) -> Child {
    use std::os::unix::process::CommandExt;
    cmd.process_group(0).spawn().unwrap()
}

/// SIGKILL to the whole process group of `child`: coupler and peers die at once.
fn kill_group(child: &mut Child) {
    // SAFETY: kill(2) on the process group the test created.
    unsafe {
        libc::kill(-(child.id() as libc::pid_t), libc::SIGKILL);
    }
    let _ = child.wait();
    // the peers are not our children: give them a moment to be gone
    std::thread::sleep(Duration::from_millis(200));
}

fn resume(run: &Path, run_id: &str, extra: &[&str]) -> Command {
    let mut c = Command::new(bin("coupler"));
    c.arg("live")
        .arg("--resume")
        .arg(run)
        .arg("--run-id")
        .arg(run_id)
        .arg("--quiet")
        .args(extra);
    c
}

/// Drops the fields that differ between any two runs of one scene:
/// wall-clock and CPU times and the run id.
fn strip(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(m) => {
            m.retain(|k, _| !matches!(k.as_str(), "wall_s" | "cpu_s" | "wall_time_ns" | "run_id"));
            m.values_mut().for_each(strip);
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(strip),
        _ => {}
    }
}

/// Every data channel of `a` and `b` carries the same messages: same
/// sequence numbers, sim times and content but for wall-clock fields.
/// (Lifecycle and log channels tell each attempt's story and differ.)
fn assert_same_data(a: &Recording, b: &Recording) {
    for c in &schemas::topics::CHANNELS {
        if c.topic.ends_with("/lifecycle") || c.topic == schemas::topics::LOG.name {
            continue;
        }
        let of = |r: &Recording| -> Vec<(u64, u64, serde_json::Value)> {
            r.entries
                .iter()
                .filter(|e| e.topic == c.topic)
                .map(|e| {
                    let mut v: serde_json::Value = serde_json::from_slice(&e.json).unwrap();
                    strip(&mut v);
                    (e.header.sequence, e.header.log_time_ns, v)
                })
                .collect()
        };
        let (x, y) = (of(a), of(b));
        assert_eq!(x.len(), y.len(), "{}: message counts", c.topic);
        for (p, q) in x.iter().zip(&y) {
            assert!(p == q, "{}: message {} differs", c.topic, p.0);
        }
    }
}

/// The scene in a scratch folder with checkpoints `every` s apart, run
/// once through into `whole`: (scene, whole, the folder for the cut run).
fn whole_run(name: &str, scene: &Path, every: f64) -> (PathBuf, PathBuf, PathBuf) {
    let dir = scratch(name);
    let scene = with_checkpoints(scene, every, &dir);
    let whole = dir.join("whole");
    live(&scene, &whole, &format!("{name}-whole"));
    (scene, whole, dir.join("cut"))
}

/// Runs `scene` once through, and once killed `kills` times at random
/// moments after a checkpoint and resumed each time (with `extra`, e.g. a
/// split of the recording); the two recordings must agree. Returns the
/// folders of the whole run and of the resumed one.
fn kill_and_resume(name: &str, scene: &Path, kills: usize, extra: &[&str]) -> (PathBuf, PathBuf) {
    let (scene, whole, cut) = whole_run(name, scene, checkpoint_every(scene));
    // the whole run's boundaries: the two newest are kept, so their spacing
    // is the checkpoint step and the newest is the last
    let (done, _) = boundaries(&whole);
    let (last, step) = match done[..] {
        [.., a, b] => (b, b - a),
        _ => panic!("{name}: the whole run left fewer than two checkpoints: {done:?}"),
    };
    let seed = seed(name);
    let points = kill_points(seed, kills, step, last, step);
    eprintln!("{name}: kill points {points:?} (boundaries every {step} windows to {last})");
    let mut first = common::live_command(&scene, &cut, &format!("{name}-cut"));
    first.args(extra);
    let mut child = spawn_in_group(first);
    for (attempt, point) in points.iter().enumerate() {
        let newest = || boundaries(&cut).0.last().copied().unwrap_or(0);
        wait_for("the chosen complete checkpoint", || {
            newest() >= point.windows
        });
        if point.inside_next {
            let reached = newest();
            wait_for("the next boundary begun, or the run's end", || {
                begun_after(&cut, reached) || child.try_wait().unwrap().is_some()
            });
        }
        assert!(
            child.try_wait().unwrap().is_none(),
            "{name}: the run ended before the kill (attempt {attempt}, {point:?}, seed {seed})"
        );
        kill_group(&mut child);
        child = spawn_in_group(resume(&cut, &format!("{name}-r{attempt}"), extra));
    }
    let status = child.wait().unwrap();
    assert!(
        status.success(),
        "{name}: the last resume failed: {status} (seed {seed})"
    );
    let a = Recording::open(&whole).unwrap();
    let b = Recording::open(&cut).unwrap();
    if extra.is_empty() {
        assert_eq!(
            schemas::recording::segments(&cut).len(),
            kills + 1,
            "{name}: one segment per resume (seed {seed})"
        );
    }
    assert_same_data(&a, &b);
    common::assert_gapless(&b, name);
    // what the killed attempts recorded is kept finished: Foxglove and
    // every reader open it
    let kept: Vec<PathBuf> = std::fs::read_dir(cut.join("interrupted"))
        .map(|d| d.filter_map(|e| e.ok()).map(|e| e.path()).collect())
        .unwrap_or_default();
    for f in &kept {
        if let Err(e) = Recording::open(f) {
            panic!("{name}: {} is left unreadable: {e}", f.display());
        }
    }
    common::assert_indexed_spans(&kept, name);
    (whole, cut)
}

fn checkpoint_every(scene: &Path) -> f64 {
    if scene.to_string_lossy().contains("mini") {
        0.1
    } else {
        1.0
    }
}

/// The well-mixed scene, killed twice (so three segments) and resumed.
#[test]
fn a_killed_well_mixed_run_resumes_identically() {
    let (_, cut) = kill_and_resume(
        "resume-well-mixed",
        &common::repo().join("scenes/well-mixed.toml"),
        2,
        &[],
    );
    common::assert_replays_bit_for_bit(&cut);
    // what the dead attempts had recorded is kept
    assert!(cut.join("interrupted").read_dir().unwrap().count() >= 2);
}

/// The well-mixed scene under `until-converged` (set in the scene), killed
/// once and resumed: the same recording, the verdicts and the macro side's
/// windows after the micro side's stop included.
#[test]
fn a_killed_until_converged_run_resumes_identically() {
    let dir = scratch("resume-policy-scene");
    let text = std::fs::read_to_string(common::repo().join("scenes/well-mixed.toml")).unwrap()
        + "\n[coupler]\nmicro_policy = \"until-converged\"\n";
    let scene = dir.join("well-mixed-until-converged.toml");
    std::fs::write(&scene, text).unwrap();
    let (whole, cut) = kill_and_resume("resume-until-converged", &scene, 1, &[]);
    let stopped = |run: &Path| {
        let rec = Recording::open(run).unwrap();
        let stops = rec
            .payloads(schemas::topics::COUPLER_LIFECYCLE)
            .unwrap()
            .into_iter()
            .filter(|l| l.event == schemas::messages::LifecycleEvent::MicroStop)
            .count();
        (stops, rec.payloads(schemas::topics::STATS).unwrap().len())
    };
    let (stops, windows) = stopped(&whole);
    assert_eq!(stops, 1, "the micro side must stop in this scene");
    assert!(windows < 30);
    assert_eq!(stopped(&cut), (stops, windows));
    common::assert_replays_bit_for_bit(&cut);
    // after the stop no side writes a checkpoint that could not complete
    for run in [&whole, &cut] {
        common::assert_only_complete_boundaries(run);
        let (done, _) = boundaries(run);
        assert!(
            done.last().is_some_and(|&w| w as usize <= windows),
            "{done:?}"
        );
    }
}

/// The well-mixed scene under `bursts`, killed once and resumed: the
/// same recording. Checkpoints are written in lockstep only, so a kill
/// after the first pause resumes from the boundary before it and the
/// pauses and bursts come again, decision for decision.
#[test]
fn a_killed_bursts_run_resumes_identically() {
    let dir = scratch("resume-bursts-scene");
    let text = std::fs::read_to_string(common::repo().join("scenes/well-mixed.toml")).unwrap()
        + "\n[coupler]\nmicro_policy = \"bursts\"\n";
    let scene = dir.join("well-mixed-bursts.toml");
    std::fs::write(&scene, text).unwrap();
    let (whole, cut) = kill_and_resume("resume-bursts", &scene, 1, &[]);
    let pauses = |run: &Path| {
        Recording::open(run)
            .unwrap()
            .payloads(schemas::topics::COUPLER_LIFECYCLE)
            .unwrap()
            .into_iter()
            .filter(|l| l.event == schemas::messages::LifecycleEvent::MicroPause)
            .count()
    };
    assert_eq!(pauses(&whole), 4);
    assert_eq!(pauses(&cut), 4);
    common::assert_replays_bit_for_bit(&cut);
    common::assert_only_complete_boundaries(&cut);
}

/// The mini bed (particles, gas, snapshots, warm-up), its recording split
/// every 0.1 s of sim time, killed once: the readers take the segments as
/// one recording and say what they say of the same run unsplit.
#[test]
#[ignore = "slow: ~26 s, the mini bed run twice and split"]
fn a_killed_split_bed_run_resumes_identically() {
    let (whole, cut) = kill_and_resume(
        "resume-bed",
        &common::repo().join("scenes/pseudo3d-mini.toml"),
        1,
        &["--split-duration", "0.1"],
    );
    assert!(schemas::recording::segments(&cut).len() >= 5);
    common::assert_replays_bit_for_bit(&cut);
    common::assert_report_renders(&cut, &cut.join("report"));
    // info: the same channels and counts (lifecycle and log aside)
    let info = |dir: &Path| -> Vec<String> {
        let out = run_ok(Command::new(bin("coupler")).arg("info").arg(dir));
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .skip(1)
            .filter(|l| l.starts_with('/') && !l.contains("lifecycle") && !l.contains("/log"))
            .map(String::from)
            .collect()
    };
    let lines = info(&whole);
    assert!(lines.len() >= 6, "{lines:?}");
    assert_eq!(info(&cut), lines);
    // compare: no difference, window by window
    let out = run_ok(
        Command::new(bin("coupler"))
            .arg("compare")
            .arg(&whole)
            .arg(&cut)
            .arg("--out")
            .arg(cut.join("compare")),
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("largest relative difference over 4 snapshots: mu0 0.000e0, mu2 0.000e0"),
        "{text}"
    );
}

/// A run split every 5 s of sim time, killed and resumed without the
/// split given again: the rest is split as the run began (the folder keeps
/// the setting), not written into one segment.
#[test]
fn a_resumed_split_run_keeps_its_split() {
    let name = "resume-keeps-split";
    let (scene, whole, cut) = whole_run(name, &common::repo().join("scenes/well-mixed.toml"), 1.0);
    let seed = seed(name);
    let mut state = seed;
    let mut first = common::live_command(&scene, &cut, &format!("{name}-cut"));
    first.args(["--split-duration", "5"]);
    let mut child = spawn_in_group(first);
    // a boundary in the first third: two thirds of the run come after it
    let at = 2 + (next(&mut state) % 8) as u32;
    kill_after_boundary(&mut child, &cut, at, &format!("{name} (seed {seed})"));
    run_ok(&mut resume(&cut, &format!("{name}-r"), &[]));
    let segments = schemas::recording::segments(&cut);
    // 30 s in 5 s segments, the resumed part (20 s or more) in at least 4
    assert!(
        segments.len() >= 6,
        "{name}: {} segments after the resume (seed {seed})",
        segments.len()
    );
    assert_same_data(
        &Recording::open(&whole).unwrap(),
        &Recording::open(&cut).unwrap(),
    );
}

/// Killed after a checkpoint, whose newest boundary is then damaged (one
/// bit of its micro.ckpt flipped, or its macro.ckpt cut short): the resume
/// names the damaged file, takes the boundary before it, and ends as the
/// uninterrupted run does.
#[test]
fn a_damaged_checkpoint_is_refused_and_the_one_before_used() {
    let name = "resume-damaged";
    let (scene, whole, _) = whole_run(name, &common::repo().join("scenes/well-mixed.toml"), 1.0);
    let a = Recording::open(&whole).unwrap();
    let seed = seed(name);
    let mut state = seed;
    for (k, damage) in ["flip", "cut"].into_iter().enumerate() {
        let cut = scratch(&format!("{name}-{damage}"));
        let mut child = spawn_in_group(common::live_command(
            &scene,
            &cut,
            &format!("{name}-{damage}-cut"),
        ));
        // a boundary between 5 and 20 windows, two complete by then
        let at = 5 + (next(&mut state) % 16) as u32;
        kill_after_boundary(&mut child, &cut, at, &format!("{name} (seed {seed})"));
        let done = checkpoint::complete(&cut.join(checkpoint::DIR_NAME));
        let [.., (before, _), (newest, newest_dir)] = &done[..] else {
            panic!("{name}: fewer than two complete boundaries: {done:?}");
        };
        let file = if k == 0 {
            let f = newest_dir.join("micro.ckpt");
            let mut bytes = std::fs::read(&f).unwrap();
            let at = (next(&mut state) as usize) % bytes.len();
            bytes[at] ^= 1 << (next(&mut state) % 8);
            std::fs::write(&f, bytes).unwrap();
            f
        } else {
            let f = newest_dir.join("macro.ckpt");
            let bytes = std::fs::read(&f).unwrap();
            std::fs::write(&f, &bytes[..bytes.len() / 2]).unwrap();
            f
        };
        let out = resume(&cut, &format!("{name}-{damage}-r"), &[])
            .stderr(std::process::Stdio::piped())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            out.status.success(),
            "{name} ({damage}, seed {seed}): the resume failed: {err}"
        );
        assert!(
            err.contains(&format!("checkpoint w{newest:06} not used"))
                && err.contains(&file.display().to_string())
                && err.contains("damaged"),
            "{name} ({damage}, seed {seed}): the damaged file is not named: {err}"
        );
        let b = Recording::open(&cut).unwrap();
        assert_eq!(
            resumed_from(&b),
            format!("w{before:06}"),
            "{damage}, seed {seed}"
        );
        assert_same_data(&a, &b);
        common::assert_gapless(&b, name);
    }
}

/// Killed while a checkpoint is being written (each write stretched to
/// 1.5 s): that boundary is incomplete and never used; the resume takes
/// the one before and still ends identically.
#[test]
fn a_checkpoint_cut_short_is_never_used() {
    let name = "resume-torn";
    let (scene, whole, cut) = whole_run(name, &common::repo().join("scenes/well-mixed.toml"), 1.0);
    let mut cmd = common::live_command(&scene, &cut, &format!("{name}-cut"));
    cmd.env("FBAGG_TEST_CHECKPOINT_STALL_MS", "1500");
    let mut child = spawn_in_group(cmd);
    let mut torn = 0;
    wait_for("a write in progress after a complete checkpoint", || {
        let (done, writing) = boundaries(&cut);
        match (done.last(), writing.iter().max()) {
            (Some(d), Some(&w)) if w > *d => {
                torn = w;
                true
            }
            _ => false,
        }
    });
    kill_group(&mut child);
    let (done, _) = boundaries(&cut);
    assert!(!done.contains(&torn), "w{torn} completed after all");
    let last = *done.last().unwrap();
    run_ok(&mut resume(&cut, &format!("{name}-r"), &[]));
    let a = Recording::open(&whole).unwrap();
    let b = Recording::open(&cut).unwrap();
    assert_eq!(
        resumed_from(&b),
        format!("w{last:06}"),
        "the torn w{torn} must not be used"
    );
    assert_same_data(&a, &b);
}

/// `coupler recover DIR` on a split run killed outright: a new folder with
/// every segment finished, gapless, each message the uninterrupted run's.
#[test]
fn a_killed_split_run_recovers_as_a_folder() {
    let name = "recover-folder";
    let (scene, whole, cut) = whole_run(name, &common::repo().join("scenes/well-mixed.toml"), 1.0);
    let mut cmd = common::live_command(&scene, &cut, &format!("{name}-cut"));
    cmd.args(["--split-duration", "5"]);
    let mut child = spawn_in_group(cmd);
    // a segment's file exists before its first bytes reach the disk (the
    // writer buffers): wait for bytes in the second, so that there is a
    // second to recover
    wait_for("a second segment with bytes in it", || {
        let s = schemas::recording::segments(&cut);
        s.len() >= 2 && !schemas::reader::never_written(&s[1])
    });
    kill_group(&mut child);
    // a segment opened after that and killed before its first bytes holds
    // nothing and is left out, as is the one written below
    let segments = schemas::recording::segments(&cut);
    let n = segments.len();
    let kept = n - segments
        .iter()
        .skip(1)
        .rev()
        .take_while(|f| schemas::reader::never_written(f))
        .count();
    assert!(kept >= 2);
    // and as if killed the moment it opened one more segment: an empty file
    std::fs::write(schemas::recording::segment_path(&cut, n), b"").unwrap();
    let out = cut.with_file_name("recovered");
    run_ok(
        Command::new(bin("coupler"))
            .arg("recover")
            .arg(&cut)
            .arg("--out")
            .arg(&out),
    );
    let a = Recording::open(&whole).unwrap();
    let b = Recording::open(&out).unwrap();
    common::assert_gapless(&b, name);
    let stats = |r: &Recording| -> Vec<Vec<u8>> {
        r.entries
            .iter()
            .filter(|e| e.topic == schemas::topics::KERNEL.name)
            .map(|e| e.json.clone())
            .collect()
    };
    let (x, y) = (stats(&a), stats(&b));
    assert!(!y.is_empty() && y.len() <= x.len());
    assert_eq!(
        &x[..y.len()],
        &y[..],
        "the recovered kernel updates are the whole run's"
    );
    assert_eq!(
        schemas::recording::segments(&out).len(),
        kept,
        "the empty ones left out"
    );
    // the folder it was given is left as it was
    assert_eq!(schemas::recording::segments(&cut).len(), n + 1);
    // and it resumes: the empty segment is set aside, the rest cut
    run_ok(&mut resume(
        &cut,
        &format!("{name}-r"),
        &["--split-duration", "5"],
    ));
    assert_same_data(&a, &Recording::open(&cut).unwrap());
}

/// Three terminals: the peers started by hand with `--checkpoints`, all
/// three killed, then resumed by hand (`coupler live --attach --resume`,
/// each peer `--resume` on the run's folder): the same recording.
#[test]
fn a_run_started_by_hand_resumes_by_hand() {
    use std::os::unix::process::CommandExt;
    let name = "resume-by-hand";
    let (scene, whole, cut) = whole_run(name, &common::repo().join("scenes/well-mixed.toml"), 1.0);
    std::fs::create_dir_all(&cut).unwrap();
    let ckpt = cut.join("checkpoints");
    let peer = |bin_name: &str, run_id: &str, resume: bool| {
        let mut c = Command::new(bin(bin_name));
        c.arg("run").arg(&scene).arg("--run-id").arg(run_id);
        if resume {
            c.arg("--resume").arg(&cut);
        } else {
            c.arg("--checkpoints").arg(&ckpt);
        }
        c.process_group(0).spawn().unwrap()
    };
    let id = format!("{name}-1");
    let mut all = vec![
        peer("macro-pbe", &id, false),
        peer("micro-dpm", &id, false),
        {
            let mut c = common::live_command(&scene, &cut, &id);
            c.arg("--attach");
            spawn_in_group(c)
        },
    ];
    wait_for("a complete checkpoint", || !boundaries(&cut).0.is_empty());
    for p in &mut all {
        kill_group(p);
    }
    let id = format!("{name}-2");
    let mut coupler = spawn_in_group(resume(&cut, &id, &["--attach"]));
    let mut peers = [peer("macro-pbe", &id, true), peer("micro-dpm", &id, true)];
    let (status, _) = common::wait_within(&mut coupler, Duration::from_secs(120), name);
    for p in &mut peers {
        let _ = p.wait();
    }
    assert!(status.success(), "the resumed coupler failed: {status}");
    let a = Recording::open(&whole).unwrap();
    let b = Recording::open(&cut).unwrap();
    assert_same_data(&a, &b);
}
