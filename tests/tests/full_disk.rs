//! A disk that fills during `coupler live` (a 100 KiB tmpfs; the tests run
//! as root, as CI does): the run stops with exit 2 and a message that
//! names the file, the cause and the space left, not only "I/O error",
//! as soon as the write fails (it used to run on, unrecorded, to its end).

use std::process::Command;

mod common;
use common::{live_command, repo, scratch};

/// Writes `dir/fill` until the disk holding `dir` is full.
fn fill(dir: &std::path::Path) {
    use std::io::Write;
    let mut f = std::fs::File::create(dir.join("fill")).unwrap();
    let block = vec![0u8; 64 * 1024];
    while f.write_all(&block).and_then(|()| f.flush()).is_ok() {}
}

/// A tmpfs of `size` (e.g. "100k") mounted on `dir`, made first.
fn mount_tmpfs(dir: &std::path::Path, size: &str) {
    std::fs::create_dir_all(dir).unwrap();
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
        .arg(dir)
        .status()
        .unwrap();
    assert!(
        mounted.success(),
        "mount a {size} tmpfs (the tests need root, as in CI)"
    );
}

#[test]
fn a_full_disk_is_named_with_its_free_space() {
    let dir = scratch("full-disk");
    let small = dir.join("small");
    mount_tmpfs(&small, "100k");
    // not --quiet: the end-of-run summary must not come, the run stops at
    // the failed write instead of going on unrecorded
    let out = Command::new(common::bin("coupler"))
        .arg("live")
        .arg(repo().join("scenes/pseudo3d-mini.toml"))
        .arg("--out")
        .arg(small.join("run"))
        .arg("--run-id")
        .arg(format!("full-{}", std::process::id()))
        .output()
        .unwrap();
    let _ = Command::new("umount").arg(&small).status();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("run.mcap")
            && err.contains("No space left on device")
            && err.contains("MB free on the disk holding"),
        "{err}"
    );
    assert!(
        !err.contains("at the end:"),
        "the run went on after its recording failed:\n{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A resume on a full disk (a 3 MiB tmpfs filled after the run was
/// killed at its third checkpoint boundary) says the disk is the cause,
/// with the space left, not that no checkpoint matches; with room made,
/// the same resume goes on and ends the run, gapless; a report onto the
/// disk filled again names the figure it was writing and the space left.
#[test]
fn a_resume_on_a_full_disk_names_the_disk_and_goes_on_once_there_is_room() {
    use std::os::unix::process::CommandExt;
    let dir = scratch("full-disk-resume");
    let small = dir.join("small");
    mount_tmpfs(&small, "3m");
    let text = std::fs::read_to_string(repo().join("scenes/pseudo3d-mini.toml")).unwrap();
    assert!(text.contains("end_s = 0.6\n"));
    let scene = dir.join("mini.toml");
    std::fs::write(
        &scene,
        text.replace("end_s = 0.6\n", "end_s = 0.6\ncheckpoint_every_s = 0.1\n"),
    )
    .unwrap();
    let run = small.join("run");
    let run_id = format!("full-resume-{}", std::process::id());
    let mut child = live_command(&scene, &run, &run_id)
        .process_group(0)
        .spawn()
        .unwrap();
    common::wait_for("the third boundary", || {
        common::boundaries(&run).0.contains(&3)
    });
    // SAFETY: kill(2) on the process group this test made.
    unsafe {
        libc::kill(-(child.id() as libc::pid_t), libc::SIGKILL);
    }
    let _ = child.wait();
    std::thread::sleep(std::time::Duration::from_millis(300));
    // fill the disk
    fill(&small);
    let resume = || {
        Command::new(common::bin("coupler"))
            .args(["live", "--resume"])
            .arg(&run)
            .arg("--quiet")
            .output()
            .unwrap()
    };
    let full = resume();
    let err = String::from_utf8_lossy(&full.stderr).into_owned();
    let fill_removed = std::fs::remove_file(small.join("fill"));
    let again = resume();
    let err_again = String::from_utf8_lossy(&again.stderr).into_owned();
    let rec = schemas::reader::Recording::open(&run);
    // and a report onto the disk filled again names the file and the space
    fill(&small);
    let report = Command::new(common::bin("coupler"))
        .arg("report")
        .arg(&run)
        .arg("--out")
        .arg(small.join("report"))
        .output()
        .unwrap();
    let report_err = String::from_utf8_lossy(&report.stderr).into_owned();
    let _ = Command::new("umount").arg(&small).status();
    fill_removed.unwrap();
    assert_eq!(full.status.code(), Some(2), "{err}");
    assert!(
        err.contains("cannot resume")
            && err.contains("No space left on device")
            && err.contains("MB free on the disk holding")
            && !err.contains("no checkpoint"),
        "{err}"
    );
    assert!(again.status.success(), "with room: {err_again}");
    common::assert_gapless(&rec.unwrap(), "the resumed run");
    assert!(!report.status.success(), "{report_err}");
    assert!(
        report_err.contains("writing ")
            && report_err.contains(".svg")
            && report_err.contains("No space left on device")
            && report_err.contains("MB free on the disk holding"),
        "{report_err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
