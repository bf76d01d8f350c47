//! Bad input, from the table in `tests/data/bad_input.toml`: every case must
//! end with a message that names the file or the key and exit status 2,
//! never a panic or a backtrace.

use std::path::Path;
use std::process::Command;

use serde::Deserialize;

mod common;
use common::{bin, live, repo, scratch};

#[derive(Deserialize)]
struct Table {
    scene: Vec<SceneCase>,
    command: Vec<CommandCase>,
    recording: Vec<RecordingCase>,
}

#[derive(Deserialize)]
struct SceneCase {
    name: String,
    /// The scene file the edits apply to (scenes/quickstart.toml when absent).
    #[serde(default)]
    base: Option<String>,
    /// The programs that must refuse it (all three when absent).
    #[serde(default)]
    programs: Option<Vec<String>>,
    edit: Vec<[String; 2]>,
    expect: Vec<String>,
}

#[derive(Deserialize)]
struct CommandCase {
    name: String,
    args: Vec<String>,
    expect: Vec<String>,
}

#[derive(Deserialize)]
struct RecordingCase {
    name: String,
    make: String,
    expect: Vec<String>,
}

/// Runs a command that must fail cleanly; returns its stderr.
fn fails_cleanly(
    case: &str,
    cmd: &mut Command,
    expect: &[String],
    names: Option<&str>,
) -> Result<(), String> {
    let out = cmd.output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    let mut problems = Vec::new();
    if out.status.code() != Some(2) {
        problems.push(format!("exit status {:?}, want 2", out.status.code()));
    }
    if err.contains("panicked") || err.contains("RUST_BACKTRACE") || err.contains("stack backtrace")
    {
        problems.push("it panicked".into());
    }
    // a path or a recorded string may hold escape sequences: the terminal
    // gets them escaped, never raw (line ends and tabs are the program's own)
    if let Some(c) = err
        .chars()
        .find(|c| c.is_control() && *c != '\n' && *c != '\t')
    {
        problems.push(format!(
            "a raw control character {c:?} reached the terminal"
        ));
    }
    for e in expect {
        if !err.contains(e.as_str()) {
            problems.push(format!("message lacks {e:?}"));
        }
    }
    if let Some(n) = names
        && !err.contains(n)
    {
        problems.push(format!("message does not name {n}"));
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(format!(
            "{case}: {}\n  stderr: {}",
            problems.join("; "),
            err.trim()
        ))
    }
}

#[test]
fn every_bad_input_gets_a_clear_message_and_exit_2() {
    let table: Table =
        toml::from_str(&std::fs::read_to_string(repo().join("tests/data/bad_input.toml")).unwrap())
            .unwrap();
    let total = table.scene.len() + table.command.len() + table.recording.len();
    // the README says how many: it must say the table's number
    let readme = std::fs::read_to_string(repo().join("README.md")).unwrap();
    let said: usize = readme
        .split("`tests/data/bad_input.toml` lists ")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .expect("README: \"`tests/data/bad_input.toml` lists N cases\"");
    assert_eq!(
        total, said,
        "README says {said} bad-input cases, the table has {total}"
    );
    assert!(
        total >= 30,
        "the table must keep at least 30 cases, has {total}"
    );
    let dir = scratch("bad-input");
    let quickstart = std::fs::read_to_string(repo().join("scenes/quickstart.toml")).unwrap();
    let mut failures = Vec::new();

    for (k, case) in table.scene.iter().enumerate() {
        let mut text = match &case.base {
            Some(b) => std::fs::read_to_string(repo().join(b)).unwrap(),
            None => quickstart.clone(),
        };
        for [old, new] in &case.edit {
            assert!(
                text.contains(old.as_str()),
                "{}: {old:?} is not in the base scene",
                case.name
            );
            text = text.replacen(old.as_str(), new, 1);
        }
        let path = dir.join(format!("case-{k}.toml"));
        std::fs::write(&path, text).unwrap();
        let name = path.display().to_string();
        // the same scene through each program that reads scenes
        let all = ["coupler", "micro-dpm", "macro-pbe"]
            .map(String::from)
            .to_vec();
        for program in case.programs.as_ref().unwrap_or(&all) {
            let program = program.as_str();
            let mut cmd = Command::new(bin(program));
            if program == "coupler" {
                cmd.arg("live")
                    .arg(&path)
                    .arg("--out")
                    .arg(dir.join("never"));
            } else {
                cmd.arg("run").arg(&path).arg("--run-id").arg("never");
            }
            if let Err(e) = fails_cleanly(
                &format!("{} ({program})", case.name),
                &mut cmd,
                &case.expect,
                Some(&name),
            ) {
                failures.push(e);
            }
        }
    }

    // a real recording for the cases that need one
    let rec_dir = dir.join("rec");
    live(
        &repo().join("scenes/quickstart.toml"),
        &rec_dir,
        &format!("bad-{}", std::process::id()),
    );
    let good = rec_dir.join("run.mcap");
    for case in &table.command {
        let fifo = dir.join("fifo.toml");
        if case.args.iter().any(|a| a == "@FIFO") && !fifo.exists() {
            make_fifo(&fifo);
        }
        let mut args = case.args.iter().map(|a| {
            if a == "@FIFO" {
                fifo.display().to_string()
            } else if a == "@RECORDING" {
                good.display().to_string()
            } else {
                a.replace("@REPO", &repo().display().to_string())
                    .replace("@SCRATCH", &dir.display().to_string())
            }
        });
        let mut cmd = Command::new(bin(&args.next().unwrap()));
        cmd.args(args);
        if let Err(e) = fails_cleanly(&case.name, &mut cmd, &case.expect, None) {
            failures.push(e);
        }
    }

    let bytes = std::fs::read(&good).unwrap();
    for case in &table.recording {
        let path = dir.join(format!("{}.mcap", case.make));
        match case.make.as_str() {
            "missing" => {}
            "empty" => std::fs::write(&path, b"").unwrap(),
            "truncated" => std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap(),
            "corrupted" => {
                let mut b = bytes.clone();
                let mid = b.len() / 2;
                for x in &mut b[mid..mid + 64] {
                    *x ^= 0x5a;
                }
                std::fs::write(&path, b).unwrap();
            }
            "foreign" => std::fs::copy(repo().join("scenes/quickstart.toml"), &path)
                .map(|_| ())
                .unwrap(),
            "fifo" => make_fifo(&path),
            "folder" => std::fs::create_dir_all(&path).unwrap(),
            other => panic!("unknown recording case {other}"),
        }
        let name = path.display().to_string();
        let mut cmd = Command::new(bin("macro-pbe"));
        cmd.arg("replay").arg(Path::new(&path));
        if let Err(e) = fails_cleanly(&case.name, &mut cmd, &case.expect, Some(&name)) {
            failures.push(e);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        failures.is_empty(),
        "{} of {total} cases failed:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// A named FIFO at `path` (no writer ever opens it).
fn make_fifo(path: &Path) {
    let c = std::ffi::CString::new(path.as_os_str().as_encoded_bytes()).unwrap();
    // SAFETY: mkfifo(3) with a NUL-terminated path.
    assert_eq!(
        unsafe { libc::mkfifo(c.as_ptr(), 0o644) },
        0,
        "mkfifo {}",
        path.display()
    );
}
