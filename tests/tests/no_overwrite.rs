//! A recording is never destroyed by the next run: bad arguments are found
//! before the disk is touched, an existing `run.mcap` is refused without
//! `--force`, a folder another run is writing is refused always, a run id in
//! use is refused at once, and without `--out` every run gets a fresh folder
//! with `runs/latest` pointing at the newest.

use std::os::unix::process::CommandExt;
use std::process::{Command, Stdio};
use std::time::Duration;

use schemas::reader::Recording;

mod common;
use common::{bin, live, live_command, repo, scratch};

fn stderr_of(cmd: &mut Command) -> (Option<i32>, String) {
    let out = cmd.output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn an_existing_recording_survives_bad_arguments_and_a_second_run() {
    let dir = scratch("no-overwrite");
    let scene = repo().join("scenes/quickstart.toml");
    let out = dir.join("run");
    live(&scene, &out, &format!("keep-{}", std::process::id()));
    let mcap = out.join("run.mcap");
    let before = std::fs::read(&mcap).unwrap();
    // a bad run id: refused, the file untouched
    let (code, err) = stderr_of(live_command(&scene, &out, "bad id").arg("--force"));
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--run-id"), "{err}");
    assert_eq!(
        std::fs::read(&mcap).unwrap(),
        before,
        "a bad run id touched the recording"
    );
    // a good run into the same folder without --force: refused, untouched
    let (code, err) = stderr_of(&mut live_command(
        &scene,
        &out,
        &format!("again-{}", std::process::id()),
    ));
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("never overwritten") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(std::fs::read(&mcap).unwrap(), before);
    // with --force: replaced by a finished recording
    common::run_ok(
        live_command(&scene, &out, &format!("force-{}", std::process::id())).arg("--force"),
    );
    Recording::open(&mcap).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_folder_being_written_and_a_run_id_in_use_are_refused_at_once() {
    let dir = scratch("busy");
    // a run that cannot end by itself while the test runs (600 s of sim
    // time at ~1 s of wall per sim second): it is running while the second
    // one starts, whatever the machine's load, and is stopped by Ctrl-C
    let text = std::fs::read_to_string(repo().join("scenes/quickstart.toml")).unwrap();
    let scene = dir.join("slow.toml");
    std::fs::write(
        &scene,
        text.replace("eta_true_per_s = 400.0", "eta_true_per_s = 1.0e5")
            .replace("end_s = 6.0", "end_s = 600.0")
            .replace("success_probability = 0.001", "success_probability = 1e-7"),
    )
    .unwrap();
    let out = dir.join("first");
    let id = format!("dup-{}", std::process::id());
    let mut first = live_command(&scene, &out, &id);
    let first = first
        .process_group(0)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while !out.join("run.mcap").exists() {
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "the first run wrote no recording in 60 s"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    // the same folder, another run id, even with --force
    let (code, err) = stderr_of(live_command(&scene, &out, &format!("{id}-b")).arg("--force"));
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("being written by another run"), "{err}");
    // the same run id, another folder
    let (code, err) = stderr_of(&mut live_command(&scene, &dir.join("second"), &id));
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains(&format!("run id {id} is in use")), "{err}");
    assert!(
        !dir.join("second").join("run.mcap").exists(),
        "the refused run wrote a recording"
    );
    // the same run id from a shell with another TMPDIR: the bus's names are
    // the machine's, so the claim is too
    let other_tmp = dir.join("other-tmp");
    std::fs::create_dir_all(&other_tmp).unwrap();
    let (code, err) =
        stderr_of(live_command(&scene, &dir.join("third"), &id).env("TMPDIR", &other_tmp));
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains(&format!("run id {id} is in use")), "{err}");
    // the first was still running (it cannot have reached its end), is
    // stopped as by a terminal's Ctrl-C, and leaves its recording finished
    common::ctrl_c_group(&first);
    let first = first.wait_with_output().unwrap();
    assert_eq!(
        first.status.code(),
        Some(130),
        "first run: {}\n{}",
        first.status,
        String::from_utf8_lossy(&first.stderr)
    );
    let rec = Recording::open(&out.join("run.mcap")).unwrap();
    common::assert_gapless(&rec, "first run");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn without_out_every_run_gets_a_fresh_folder_and_latest_follows() {
    let dir = scratch("fresh");
    let scene = repo().join("scenes/quickstart.toml");
    let run = |k: u32| {
        common::run_ok(
            Command::new(bin("coupler"))
                .current_dir(&dir)
                .arg("live")
                .arg(&scene)
                .arg("--run-id")
                .arg(format!("fresh-{}-{k}", std::process::id()))
                .arg("--quiet"),
        )
    };
    run(1);
    run(2);
    let runs = dir.join("runs");
    let mut folders: Vec<_> = std::fs::read_dir(&runs)
        .unwrap()
        .flatten()
        .filter(|e| e.file_type().unwrap().is_dir())
        .map(|e| e.file_name().into_string().unwrap())
        .collect();
    folders.sort();
    assert_eq!(folders.len(), 2, "{folders:?}");
    for f in &folders {
        assert!(f.starts_with("quickstart-"), "{f}");
        Recording::open(&runs.join(f).join("run.mcap")).unwrap();
    }
    let latest = std::fs::read_link(runs.join("latest")).unwrap();
    let newest = std::fs::read_dir(&runs)
        .unwrap()
        .flatten()
        .filter(|e| e.file_type().unwrap().is_dir())
        .max_by_key(|e| e.metadata().unwrap().modified().unwrap())
        .unwrap()
        .file_name();
    assert_eq!(latest.as_os_str(), newest, "latest points at {latest:?}");
    assert!(runs.join("latest/run.mcap").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// A fresh run goes only into a new folder, an empty one or a run's
/// folder: not into one holding other files (`--out /`, a home folder),
/// and not to a path with a control character; nothing is written.
#[test]
fn a_run_goes_only_into_a_new_empty_or_run_folder() {
    let dir = scratch("not-a-run-folder");
    let scene = repo().join("scenes/quickstart.toml");
    let other = dir.join("papers");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("draft.txt"), b"mine").unwrap();
    let (code, err) = stderr_of(&mut live_command(
        &scene,
        &other,
        &format!("notrun-{}", std::process::id()),
    ));
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("holds other files and no run"), "{err}");
    let names: Vec<_> = std::fs::read_dir(&other)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(
        names,
        ["draft.txt"],
        "the refused run wrote into the folder"
    );
    let escape = dir.join("p/esc\u{1b}[31m\u{7}");
    let (code, err) = stderr_of(&mut live_command(
        &scene,
        &escape,
        &format!("esc-{}", std::process::id()),
    ));
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("control character") && !err.contains('\u{1b}'),
        "{err:?}"
    );
    assert!(!escape.exists());
    // an empty folder is taken
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    live(&scene, &empty, &format!("empty-{}", std::process::id()));
    assert!(empty.join("run.mcap").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}
