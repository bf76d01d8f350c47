//! A reader that closes the pipe early (`coupler info RUN.mcap | head`)
//! ends a printing command quietly, as any Unix tool: no panic, no
//! backtrace.

use std::process::{Command, Stdio};

mod common;
use common::{bin, repo, scratch};

#[test]
fn a_closed_output_pipe_is_no_panic() {
    let out = scratch("broken-pipe");
    let out = out.to_str().unwrap();
    for args in [
        vec!["macro-pbe", "bench", "--out", out],
        vec![
            "micro-dpm",
            "theory",
            "kinetic",
            "--phi",
            "0.1",
            "--side",
            "6",
            "--collisions",
            "2000",
        ],
    ] {
        let mut child = Command::new(bin(args[0]))
            .args(&args[1..])
            .current_dir(repo())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // the reader goes away before the first line
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        assert_ne!(out.status.code(), Some(101), "{args:?}: {stderr}");
        // and it stops there, as `yes | head` does: ended by SIGPIPE at
        // its first line, not run on to the end with its output lost
        use std::os::unix::process::ExitStatusExt;
        assert_eq!(
            out.status.signal(),
            Some(libc::SIGPIPE),
            "{args:?}: {:?}: {stderr}",
            out.status
        );
    }
}
