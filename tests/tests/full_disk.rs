//! A disk that fills during `coupler live` (a 200 KiB tmpfs; the tests run
//! as root, as CI does): the run stops with exit 2 and a message that
//! names the file, the cause and the space left, not only "I/O error".

use std::process::Command;

mod common;
use common::{live_command, repo, scratch};

#[test]
fn a_full_disk_is_named_with_its_free_space() {
    let dir = scratch("full-disk");
    let small = dir.join("small");
    std::fs::create_dir_all(&small).unwrap();
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=200k", "tmpfs"])
        .arg(&small)
        .status()
        .unwrap();
    assert!(
        mounted.success(),
        "mount a 200 KiB tmpfs (the tests need root, as in CI)"
    );
    let out = live_command(
        &repo().join("scenes/pseudo3d-mini.toml"),
        &small.join("run"),
        &format!("full-{}", std::process::id()),
    )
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
    let _ = std::fs::remove_dir_all(&dir);
}
