//! `coupler table` as a job array and across kills: the GNU parallel
//! command list and the Slurm array script (each task run as the scheduler
//! would), merged, give the table `coupler table` gives; a table killed
//! outright inside a scene resumes from the scene's checkpoint to the same
//! row.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

mod common;
use common::{bin, repo, run_ok, scratch};

/// The well-mixed scene over 12 windows, and a copy with another seed.
fn scenes(dir: &Path) -> Vec<PathBuf> {
    let base = std::fs::read_to_string(repo().join("scenes/well-mixed.toml")).unwrap();
    let other = base.replacen("seed = 1\n", "seed = 2\n", 1).replacen(
        "name = \"well-mixed\"",
        "name = \"well-mixed-b\"",
        1,
    );
    assert_ne!(base, other);
    let b = dir.join("well-mixed-b.toml");
    std::fs::write(&b, other).unwrap();
    vec![repo().join("scenes/well-mixed.toml"), b]
}

const TIMES: [&str; 2] = ["--end", "12"];

fn table(scenes: &[PathBuf], out: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(bin("coupler"));
    c.arg("table")
        .args(scenes)
        .args(TIMES)
        .args(extra)
        .arg("--out")
        .arg(out);
    c
}

/// The table without its wall-time column (the one that may differ).
fn without_wall(csv: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(csv).unwrap();
    let wall = text
        .lines()
        .next()
        .unwrap()
        .split(',')
        .position(|h| h == "wall_s")
        .unwrap();
    text.lines()
        .map(|l| {
            l.split(',')
                .enumerate()
                .filter(|(k, _)| *k != wall)
                .map(|(_, f)| f)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect()
}

/// `--emit-jobs parallel` run by GNU parallel, and `--emit-jobs slurm`
/// run task by task with `SLURM_ARRAY_TASK_ID` as Slurm sets it, each
/// merged, equal `coupler table`'s own table row for row.
#[test]
fn job_arrays_merge_to_the_same_table() {
    let dir = scratch("table-arrays");
    let scenes = scenes(&dir);
    let whole = dir.join("whole");
    run_ok(&mut table(&scenes, &whole, &[]));
    let want = without_wall(&whole.join("eta-table.csv"));
    assert_eq!(want.len(), 3, "{want:?}");

    let par = dir.join("parallel");
    run_ok(&mut table(&scenes, &par, &["--emit-jobs", "parallel"]));
    let jobs = std::fs::File::open(par.join("jobs.txt")).unwrap();
    let ran = Command::new("parallel")
        .args(["--will-cite", "--jobs", "2"])
        .stdin(jobs)
        .output()
        .expect("GNU parallel is needed (Debian: apt-get install parallel; .ci/run installs it)");
    assert!(
        ran.status.success(),
        "{}",
        String::from_utf8_lossy(&ran.stderr)
    );
    run_ok(
        Command::new(bin("coupler"))
            .args(["table", "--merge"])
            .arg(&par),
    );
    assert_eq!(without_wall(&par.join("eta-table.csv")), want);

    let slurm = dir.join("slurm");
    run_ok(&mut table(&scenes, &slurm, &["--emit-jobs", "slurm"]));
    let script = slurm.join("jobs.sbatch");
    let text = std::fs::read_to_string(&script).unwrap();
    assert!(text.contains("#SBATCH --array=0-1"), "{text}");
    // merging before every task is done names the missing ones
    let early = Command::new(bin("coupler"))
        .args(["table", "--merge"])
        .arg(&slurm)
        .output()
        .unwrap();
    assert!(!early.status.success());
    assert!(
        String::from_utf8_lossy(&early.stderr).contains("array indices 0,1"),
        "{}",
        String::from_utf8_lossy(&early.stderr)
    );
    for task in ["0", "1"] {
        run_ok(
            Command::new("bash")
                .arg(&script)
                .env("SLURM_ARRAY_TASK_ID", task),
        );
    }
    run_ok(
        Command::new(bin("coupler"))
            .args(["table", "--merge"])
            .arg(&slurm),
    );
    assert_eq!(without_wall(&slurm.join("eta-table.csv")), want);
}

/// A table killed (SIGKILL) inside a scene goes on with `--resume` from
/// the scene's checkpoint, not from its start, to the row an uninterrupted
/// table gives.
#[test]
fn a_killed_table_resumes_inside_its_scene() {
    use std::os::unix::process::CommandExt;
    let dir = scratch("table-kill");
    let scene = vec![repo().join("scenes/well-mixed.toml")];
    let whole = dir.join("whole");
    run_ok(&mut table(&scene, &whole, &[]));
    let cut = dir.join("cut");
    let mut child = table(&scene, &cut, &[]).process_group(0).spawn().unwrap();
    let ckpt = cut.join("checkpoints/well-mixed.ckpt");
    let start = Instant::now();
    while !ckpt.is_file() {
        assert!(start.elapsed() < Duration::from_secs(120), "no checkpoint");
        assert!(
            child.try_wait().unwrap().is_none(),
            "ended before a checkpoint"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    // SAFETY: kill(2) on the process group the test created.
    unsafe {
        libc::kill(-(child.id() as libc::pid_t), libc::SIGKILL);
    }
    let _ = child.wait();
    assert!(ckpt.is_file());
    let out = run_ok(&mut table(&scene, &cut, &["--resume"]));
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(said.contains("resuming from its checkpoint"), "{said}");
    assert_eq!(
        without_wall(&cut.join("eta-table.csv")),
        without_wall(&whole.join("eta-table.csv"))
    );
    assert!(!ckpt.exists(), "a finished scene's checkpoint is removed");
}

/// A path with a control character is refused before any script is
/// written (a newline would end the job's command there and run the rest
/// as another); one with every other shell metacharacter stays one
/// argument in both scripts, and nothing it spells is run.
#[test]
fn job_scripts_keep_every_path_one_argument() {
    let dir = scratch("table-quoting");
    let scenes = scenes(&dir);
    let pwned = dir.join("pwned");
    for kind in ["parallel", "slurm"] {
        let bad = dir.join(format!("jobs-{kind}/nl\ntouch {}\n", pwned.display()));
        let o = table(&scenes, &bad, &["--emit-jobs", kind])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{kind}: a newline in --out was taken");
        assert!(
            err.contains("control character") && err.contains("--out"),
            "{err}"
        );
        assert!(
            !dir.join(format!("jobs-{kind}")).exists(),
            "{kind}: written anyway"
        );
        // a scene file named with a newline, too
        let odd = dir.join("odd\nname.toml");
        std::fs::copy(&scenes[0], &odd).unwrap();
        let o = table(
            std::slice::from_ref(&odd),
            &dir.join(format!("ok-{kind}")),
            &["--emit-jobs", kind],
        )
        .output()
        .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains("the scene file"),
            "{err}"
        );
        std::fs::remove_file(&odd).unwrap();
    }
    // every other metacharacter: one argument, as written
    let meta = dir.join(format!(
        "j o'b\"$(touch {p})`touch {p}`;&|<>*?[]{{}}~!#\\ %",
        p = pwned.display()
    ));
    run_ok(&mut table(&scenes, &meta, &["--emit-jobs", "parallel"]));
    let line = std::fs::read_to_string(meta.join("jobs.txt")).unwrap();
    let first = line.lines().next().unwrap();
    // the shell's own reading of the line's words, without running it
    let words = run_ok(
        Command::new("bash")
            .arg("-c")
            .arg("eval \"set -- $1\"; printf '%s\\0' \"$@\"")
            .arg("_")
            .arg(first),
    );
    let words: Vec<String> = String::from_utf8_lossy(&words.stdout)
        .split('\0')
        .filter(|w| !w.is_empty())
        .map(String::from)
        .collect();
    let out_at = words.iter().position(|w| w == "--out").unwrap();
    assert_eq!(
        words[out_at + 1],
        std::path::absolute(&meta).unwrap().to_string_lossy(),
        "{first}"
    );
    assert_eq!(
        words.last().unwrap(),
        &std::path::absolute(&scenes[0])
            .unwrap()
            .to_string_lossy()
            .into_owned()
    );
    run_ok(&mut table(&scenes, &meta, &["--emit-jobs", "slurm"]));
    let sbatch = std::fs::read_to_string(meta.join("jobs.sbatch")).unwrap();
    // bash reads the script (syntax only) without complaint
    run_ok(Command::new("bash").arg("-n").arg(meta.join("jobs.sbatch")));
    assert!(sbatch.contains("scenes=("), "{sbatch}");
    assert!(!pwned.exists(), "a path's text was run");
    let _ = std::fs::remove_dir_all(&dir);
}

fn fails(c: &mut Command) -> String {
    let out = c.output().unwrap();
    assert!(!out.status.success(), "succeeded: {c:?}");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A job array keeps to the times it was emitted with: emitted again into
/// its folder with other times, a task run with other times and a merge
/// held to other times are refused, naming the row and both times; a scene
/// given twice is one task, and two scenes of one name are refused.
#[test]
fn a_job_array_keeps_to_its_times_and_runs_a_scene_once() {
    let dir = scratch("table-array-times");
    let scenes = scenes(&dir);
    let out = dir.join("array");
    // the first scene twice (by two spellings of its path): one task
    let twice = [
        scenes[0].clone(),
        scenes[1].clone(),
        scenes[0]
            .parent()
            .unwrap()
            .join(".")
            .join(scenes[0].file_name().unwrap()),
    ];
    run_ok(&mut table(&twice, &out, &["--emit-jobs", "parallel"]));
    let jobs = std::fs::read_to_string(out.join("jobs.txt")).unwrap();
    assert_eq!(jobs.lines().count(), 2, "{jobs}");
    for line in jobs.lines() {
        run_ok(Command::new("bash").arg("-c").arg(line));
    }
    let made = "statistics from 0 s, end 12 s, 12 windows";
    // emitted again with another end: refused, nothing rewritten
    let err = fails(
        Command::new(bin("coupler"))
            .arg("table")
            .args(&scenes)
            .args(["--end", "10", "--emit-jobs", "parallel", "--out"])
            .arg(&out),
    );
    assert!(
        err.contains("well-mixed.csv") && err.contains(made),
        "{err}"
    );
    assert!(err.contains("end 10 s"), "{err}");
    assert_eq!(std::fs::read_to_string(out.join("jobs.txt")).unwrap(), jobs);
    // a task with another end does not call the row done
    let err = fails(
        Command::new(bin("coupler"))
            .args(["table", "--rows-only", "--resume", "--end", "10", "--out"])
            .arg(&out)
            .arg(&scenes[1]),
    );
    assert!(
        err.contains("well-mixed-b.csv") && err.contains(made),
        "{err}"
    );
    // the merge holds every row to the array's times
    run_ok(
        Command::new(bin("coupler"))
            .args(["table", "--merge"])
            .arg(&out),
    );
    // and a table resumed over the merged one keeps its rows only if they
    // are what it would make
    let err = fails(
        Command::new(bin("coupler"))
            .arg("table")
            .args(&scenes)
            .args(["--resume", "--end", "10", "--out"])
            .arg(&out),
    );
    assert!(err.contains("eta-table.csv") && err.contains(made), "{err}");
    std::fs::write(out.join("times.txt"), "end_s = 10\n").unwrap();
    let err = fails(
        Command::new(bin("coupler"))
            .args(["table", "--merge"])
            .arg(&out),
    );
    assert!(err.contains(made) && err.contains("end 10 s"), "{err}");
    // two scenes of one name: refused, naming both files
    let clash = dir.join("clash.toml");
    std::fs::write(
        &clash,
        std::fs::read_to_string(&scenes[1]).unwrap().replacen(
            "name = \"well-mixed-b\"",
            "name = \"well-mixed\"",
            1,
        ),
    )
    .unwrap();
    let err = fails(&mut table(
        &[scenes[0].clone(), clash.clone()],
        &dir.join("clash"),
        &[],
    ));
    assert!(
        err.contains("well-mixed.toml") && err.contains("clash.toml") && err.contains("rename one"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A table whose windows cross no whole checkpoint interval (the mini bed
/// from 0.2 s to 0.4 s by 0.05 s, checkpoints every 1 s) still writes a
/// checkpoint, at the statistics' start, and the line it prints there
/// says the scene's end and the time left at its pace.
#[test]
fn a_table_of_short_windows_checkpoints_at_the_statistics_start() {
    let dir = scratch("table-short-windows");
    let out = Command::new(bin("coupler"))
        .arg("table")
        .arg(repo().join("scenes/pseudo3d-mini.toml"))
        .args([
            "--statistics-from",
            "0.2",
            "--end",
            "0.4",
            "--window",
            "0.05",
        ])
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{said}");
    assert!(
        said.contains("pseudo3d-mini: t = 0.20 of 0.4 s, 0 windows done (")
            && said.contains(" s left at this attempt's pace; checkpoint written)"),
        "no checkpoint at the statistics' start, or no pace:\n{said}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
