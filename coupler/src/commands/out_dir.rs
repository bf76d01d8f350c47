//! Where `coupler live` records, and the promise that it never destroys a
//! recording: an existing `run.mcap` is refused unless `--force`; a folder
//! another run is writing is refused always (an exclusive `flock` on
//! `DIR/.lock`, held for the whole run); without `--out` every run gets a
//! fresh folder `runs/<scene>-<UTC time>` and `runs/latest` is a symbolic
//! link to the newest. Everything is checked before anything is written.

use std::fs::File;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

/// The folder of the default output; `latest` in it names the newest run.
pub const RUNS: &str = "runs";

/// A run's output folder, locked for as long as this lives.
#[derive(Debug)]
pub struct OutDir {
    pub path: PathBuf,
    _lock: File,
}

impl OutDir {
    /// `--out DIR` (or the default when `None`), with `--force`.
    pub fn prepare(out: Option<&Path>, force: bool, scene_name: &str) -> Result<Self> {
        match out {
            Some(dir) => Self::given(dir, force),
            None => Self::fresh(Path::new(RUNS), scene_name),
        }
    }

    /// The folder of a run being resumed: it must hold a recording; it is
    /// locked like a new one.
    pub fn existing(dir: &Path) -> Result<Self> {
        if !dir.join("run.mcap").is_file() {
            bail!(
                "--resume {}: no run.mcap there; give the folder of a run that `coupler live` wrote",
                dir.display()
            );
        }
        let lock = lock(dir)?;
        Ok(OutDir {
            path: dir.to_owned(),
            _lock: lock,
        })
    }

    fn given(dir: &Path, force: bool) -> Result<Self> {
        let mcap = dir.join("run.mcap");
        if dir.to_string_lossy().chars().any(char::is_control) {
            bail!(
                "--out {:?}: the path holds a control character (a newline, an escape): give a plain folder name",
                dir.to_string_lossy()
            );
        }
        if dir.exists() && !dir.is_dir() {
            bail!("--out {}: not a folder", dir.display());
        }
        if !is_run_folder(dir) && std::fs::read_dir(dir).is_ok_and(|mut e| e.next().is_some()) {
            bail!(
                "--out {}: a folder that holds other files and no run; a run goes only into a new folder, an empty one or a run's folder: give a new one (e.g. {})",
                dir.display(),
                dir.join("run").display()
            );
        }
        let checkpoints = dir.join(schemas::checkpoint::DIR_NAME);
        if mcap.exists()
            && !force
            && !schemas::checkpoint::complete(&checkpoints).is_empty()
            && !crate::commands::resume::run_finished(dir)
        {
            bail!(
                "{} holds a run that did not finish (interrupted or killed): go on with `coupler live --resume {}`; a new run needs another --out (--force replaces this one)",
                dir.display(),
                dir.display()
            );
        }
        if mcap.exists() && !force {
            bail!(
                "{} exists: a recording is never overwritten; give another --out, or --force to replace it",
                mcap.display()
            );
        }
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating the output folder {}", dir.display()))?;
        let lock = lock(dir)?;
        if force {
            // what --force replaces: the old run's later segments and its
            // checkpoints (a resume must never mix two runs)
            for seg in schemas::recording::segments(dir).iter().skip(1) {
                std::fs::remove_file(seg).with_context(|| format!("removing {}", seg.display()))?;
            }
            let ckpt = dir.join(schemas::checkpoint::DIR_NAME);
            if ckpt.exists() {
                std::fs::remove_dir_all(&ckpt)
                    .with_context(|| format!("removing {}", ckpt.display()))?;
            }
        } else if dir.join(schemas::checkpoint::DIR_NAME).exists() {
            bail!(
                "{} holds checkpoints of another run; `coupler live --resume {}` goes on with it, or give --force to replace it",
                dir.display(),
                dir.display()
            );
        }
        Ok(OutDir {
            path: dir.to_owned(),
            _lock: lock,
        })
    }

    fn fresh(runs: &Path, scene_name: &str) -> Result<Self> {
        std::fs::create_dir_all(runs)
            .with_context(|| format!("creating the output folder {}", runs.display()))?;
        let stem = format!("{}-{}", plain(scene_name), utc_stamp());
        // create_dir is atomic: two runs started in the same second differ by a suffix
        let mut n = 1;
        let path = loop {
            let name = if n == 1 {
                stem.clone()
            } else {
                format!("{stem}-{n}")
            };
            let path = runs.join(name);
            match std::fs::create_dir(&path) {
                Ok(()) => break path,
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && n < 1000 => n += 1,
                Err(e) => {
                    return Err(e).with_context(|| format!("creating {}", path.display()));
                }
            }
        };
        let lock = lock(&path)?;
        point_latest(runs, &path);
        Ok(OutDir { path, _lock: lock })
    }
}

/// `runs/latest` → the new folder, unless `latest` is a real folder (an
/// earlier version's output), which is left alone.
fn point_latest(runs: &Path, target: &Path) {
    let latest = runs.join("latest");
    let is_link = std::fs::symlink_metadata(&latest).is_ok_and(|m| m.file_type().is_symlink());
    if latest.exists() && !is_link {
        eprintln!(
            "coupler: {} is a folder of an earlier run, left as it is; this run records to {}",
            latest.display(),
            target.display()
        );
        return;
    }
    let name = target.file_name().map(PathBuf::from).unwrap_or_default();
    // a new link beside the old, renamed over it: never a moment without one
    let tmp = runs.join(format!(".latest.{}", std::process::id()));
    let _ = std::fs::remove_file(&tmp);
    if std::os::unix::fs::symlink(&name, &tmp).is_ok() && std::fs::rename(&tmp, &latest).is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
}

/// An exclusive lock on `dir/.lock`, with this process's pid in it.
/// A folder a run wrote: its scene, its recording or its checkpoints.
fn is_run_folder(dir: &Path) -> bool {
    [
        "scene.toml",
        "run.mcap",
        ".lock",
        schemas::checkpoint::DIR_NAME,
    ]
    .iter()
    .any(|f| dir.join(f).exists())
}

fn lock(dir: &Path) -> Result<File> {
    let path = dir.join(".lock");
    match schemas::lock_exclusive(&path) {
        Ok(file) => Ok(file),
        Err(schemas::LockError::Held(pid)) => bail!(
            "{} is being written by another run (pid {pid}); give another --out",
            dir.display()
        ),
        Err(schemas::LockError::Io(e)) => {
            Err(e).with_context(|| format!("opening {}", path.display()))
        }
    }
}

/// A scene name as a file-name part: [A-Za-z0-9._-], at most 64.
fn plain(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-') {
                c
            } else {
                '_'
            }
        })
        .take(64)
        .collect();
    let s = s.trim_start_matches('.').to_owned();
    if s.is_empty() { "run".into() } else { s }
}

/// The wall clock as YYYYmmdd-HHMMSS, UTC.
fn utc_stamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs()) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // civil from days (Howard Hinnant's algorithm)
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_plain() {
        assert_eq!(
            plain("<script>alert(1)</script>"),
            "_script_alert_1___script_"
        );
        assert_eq!(plain("..x"), "x");
        assert_eq!(plain(""), "run");
        assert_eq!(utc_stamp().len(), 15);
    }
}
