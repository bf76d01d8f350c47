//! `coupler table` as a job array: `--emit-jobs slurm|parallel` writes one
//! task per scene (a Slurm array script, or a GNU parallel command list),
//! each task (`--rows-only`) writes its scene's row to `DIR/rows/` and
//! checkpoints as it goes, so a killed or requeued task goes on where it
//! was; `--merge DIR` joins the rows into the table and draws the figures.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use schemas::scene::SceneSource;

use super::{Row, TableArgs, TableTimes, header};

/// The scheduler a job list is written for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum JobKind {
    /// A Slurm job-array script, `DIR/jobs.sbatch`.
    Slurm,
    /// A GNU parallel command list, `DIR/jobs.txt`.
    Parallel,
}

/// The scene list of an emitted job array, in the table's order.
const SCENES: &str = "scenes.txt";

/// The time options of an emitted job array (`name = value` lines, none
/// for a scene's own): `--merge` holds every row to them.
const TIMES: &str = "times.txt";

fn write_times(out: &Path, t: &TableTimes) -> Result<()> {
    let mut text = String::new();
    for (name, v) in [
        ("statistics_from_s", t.statistics_from_s),
        ("end_s", t.end_s),
        ("window_s", t.window_s),
    ] {
        if let Some(v) = v {
            text.push_str(&format!("{name} = {v}\n"));
        }
    }
    let path = out.join(TIMES);
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))
}

/// The time options an emitted array was written with; `None` for a
/// folder emitted before they were kept.
fn read_times(out: &Path) -> Result<Option<TableTimes>> {
    let path = out.join(TIMES);
    if !path.exists() {
        return Ok(None);
    }
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let mut t = TableTimes::default();
    for (k, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let bad = || {
            anyhow::anyhow!(
                "{} line {}: {line:?} is not `name = seconds` (statistics_from_s, end_s, window_s); emit the jobs again",
                path.display(),
                k + 1
            )
        };
        let (name, value) = line.split_once('=').ok_or_else(bad)?;
        let v: f64 = value.trim().parse().map_err(|_| bad())?;
        match name.trim() {
            "statistics_from_s" => t.statistics_from_s = Some(v),
            "end_s" => t.end_s = Some(v),
            "window_s" => t.window_s = Some(v),
            _ => return Err(bad()),
        }
    }
    Ok(Some(t))
}

/// The row of `source` already in `DIR/rows/`, if any, held to `times`.
fn existing_row(out: &Path, source: &SceneSource, times: &TableTimes) -> Result<Option<Row>> {
    let path = row_path(out, &source.scene.scene.name);
    if !path.is_file() {
        return Ok(None);
    }
    let mut r = super::read_rows(&path)?;
    if r.len() != 1 {
        bail!("{}: {} rows, expected one", path.display(), r.len());
    }
    let row = r.remove(0);
    times.check(&row, source, &path)?;
    Ok(Some(row))
}

fn rows_dir(out: &Path) -> PathBuf {
    out.join("rows")
}

/// A word for a POSIX shell, quoted.
fn quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// `p` as a word of a job script, quoted; refused (naming it, escaped)
/// when it is not UTF-8 or holds a control character: a newline would end
/// the command (and a `#` line) there and start another, so no quoting
/// keeps such a path one argument in a line-per-job list.
fn script_word(p: &Path, what: &str) -> Result<String> {
    let s = p.to_str().with_context(|| {
        format!(
            "{what} {} is not UTF-8: it cannot go into a job script; rename it",
            p.display()
        )
    })?;
    if s.chars().any(char::is_control) {
        bail!(
            "{what} {:?} holds a control character (a newline, a tab, an escape): it cannot go into a job script; rename it",
            s
        );
    }
    Ok(quote(s))
}

fn absolute(p: &Path) -> Result<PathBuf> {
    std::path::absolute(p).with_context(|| format!("resolving {}", p.display()))
}

/// Writes the job list for the table's scenes into `args.out`.
pub fn emit(args: &TableArgs, kind: JobKind) -> Result<()> {
    if args.scenes.is_empty() {
        bail!("--emit-jobs: no scene files given");
    }
    // every scene read now: a typo fails here, not on the cluster; one
    // task a scene
    let sources = super::unique_scenes(
        args.scenes
            .iter()
            .map(|p| SceneSource::load(Some(p)).map_err(anyhow::Error::from))
            .collect::<Result<_>>()?,
    )?;
    let out = absolute(&args.out)?;
    // rows already there were made with these times, or nothing is written
    for s in &sources {
        existing_row(&out, s, &args.times())?;
    }
    let scene_files: Vec<PathBuf> = sources
        .iter()
        .map(|s| {
            s.path
                .clone()
                .context("a scene of a job array must be a file")
        })
        .collect::<Result<_>>()?;
    let me = std::env::current_exe().context("locating the coupler binary")?;
    // every path a script holds, checked before anything is written
    let out_word = script_word(&out, "--out")?;
    let me_word = script_word(&me, "the coupler binary")?;
    let scene_words: Vec<String> = scene_files
        .iter()
        .map(|p| absolute(p).and_then(|a| script_word(&a, "the scene file")))
        .collect::<Result<_>>()?;
    std::fs::create_dir_all(out.join("logs"))
        .with_context(|| format!("creating {}", out.join("logs").display()))?;
    let scenes: Vec<PathBuf> = scene_files
        .iter()
        .map(|p| absolute(p))
        .collect::<Result<_>>()?;
    write_times(&out, &args.times())?;
    let list: String = scenes
        .iter()
        .map(|p| format!("{}\n", p.display()))
        .collect();
    std::fs::write(out.join(SCENES), list)
        .with_context(|| format!("writing {}", out.join(SCENES).display()))?;
    let mut task: Vec<String> = vec![
        me_word,
        "table".into(),
        "--rows-only".into(),
        "--resume".into(),
        "--out".into(),
        out_word,
    ];
    task.extend(args.time_options());
    let task = task.join(" ");
    let path = match kind {
        JobKind::Parallel => {
            let text: String = scene_words
                .iter()
                .map(|s| format!("{task} {s}\n"))
                .collect();
            let path = out.join("jobs.txt");
            std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
            path
        }
        JobKind::Slurm => {
            let array: String = scene_words.iter().map(|s| format!("  {s}\n")).collect();
            let text = format!(
                "#!/bin/bash
# `coupler table` as a Slurm job array: one scene per task, each writing
# its row to {rows} and checkpointing as it goes.
#   sbatch {script}
# A task that was killed (time limit, preemption) goes on from its scene's
# last checkpoint when submitted again (or requeued):
#   sbatch --array=<its indices> {script}
# When every task is done:
#   coupler table --merge {out}
#SBATCH --job-name=fbagg-table
#SBATCH --array=0-{last}
#SBATCH --cpus-per-task=2
#SBATCH --output={out}/logs/task-%a.log
#SBATCH --requeue
set -euo pipefail
scenes=(
{array})
exec {task} \"${{scenes[$SLURM_ARRAY_TASK_ID]}}\"
",
                rows = rows_dir(&out).display(),
                script = out.join("jobs.sbatch").display(),
                out = out.display(),
                last = scenes.len() - 1,
            );
            let path = out.join("jobs.sbatch");
            std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
            path
        }
    };
    println!("{}", path.display());
    eprintln!(
        "coupler table: {} tasks; {}, then `coupler table --merge {}`",
        scenes.len(),
        match kind {
            JobKind::Parallel => format!("run them with `parallel --jobs 2 < {}`", path.display()),
            JobKind::Slurm => format!("submit with `sbatch {}`", path.display()),
        },
        out.display()
    );
    Ok(())
}

/// A task: each scene whose row is not in `DIR/rows/` yet, one after another.
pub fn run_tasks(sources: &[SceneSource], args: &TableArgs) -> Result<()> {
    for s in sources {
        if existing_row(&args.out, s, &args.times())?.is_some() {
            eprintln!(
                "coupler table: {} is done ({})",
                s.display_name(),
                row_path(&args.out, &s.scene.scene.name).display()
            );
            continue;
        }
        let row = super::measure_and_forget(s, args).with_context(|| s.display_name())?;
        eprintln!(
            "coupler table: {}: η = {:.4} 1/s",
            row.scene, row.eta_ml_per_s
        );
    }
    Ok(())
}

fn row_path(out: &Path, scene: &str) -> PathBuf {
    rows_dir(out).join(format!("{scene}.csv"))
}

/// Writes one scene's row to `DIR/rows/<scene>.csv` (header and row,
/// under a temporary name, then renamed).
pub fn write_row(out: &Path, row: &Row) -> Result<()> {
    let dir = rows_dir(out);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = row_path(out, &row.scene);
    let tmp = path.with_extension("csv.tmp");
    std::fs::write(&tmp, format!("{}\n{}\n", header(), row.csv()))
        .and_then(|()| std::fs::rename(&tmp, &path))
        .with_context(|| format!("writing {}", path.display()))
}

/// `coupler table --merge DIR`: the rows of an emitted job array, joined.
pub fn merge(out: &Path) -> Result<()> {
    let list = out.join(SCENES);
    let text = std::fs::read_to_string(&list).with_context(|| {
        format!(
            "reading {} (written by `coupler table --emit-jobs`; is {} the --out of that command?)",
            list.display(),
            out.display()
        )
    })?;
    let sources: Vec<SceneSource> = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| SceneSource::load(Some(Path::new(l))).map_err(anyhow::Error::from))
        .collect::<Result<_>>()?;
    let times = read_times(out)?;
    if times.is_none() {
        eprintln!(
            "coupler table: {} has no {TIMES} (emitted by an older coupler): the rows are not checked against the array's times",
            out.display()
        );
    }
    let mut rows = Vec::new();
    let mut missing = Vec::new();
    for (k, s) in sources.iter().enumerate() {
        let path = row_path(out, &s.scene.scene.name);
        if !path.is_file() {
            missing.push(k.to_string());
            continue;
        }
        let mut r = super::read_rows(&path)?;
        if r.len() != 1 {
            bail!("{}: {} rows, expected one", path.display(), r.len());
        }
        let row = r.remove(0);
        if let Some(t) = &times {
            t.check(&row, s, &path)?;
        }
        rows.push(row);
    }
    if !missing.is_empty() {
        bail!(
            "{} of {} tasks have no row yet (array indices {}): run them again (they resume from their checkpoints), then merge",
            missing.len(),
            sources.len(),
            missing.join(",")
        );
    }
    super::finish(out, &sources, rows)
}
