//! `coupler info` and `coupler recover`: tools around recordings.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Result;
use schemas::reader::Recording;

/// Prints channels, counts, the sim-time range, the scene and the versions.
pub fn info(path: &Path) -> Result<()> {
    let rec = Recording::open(path)?;
    // a run's folder: the size of its segments, and how many
    let files = if path.is_dir() {
        schemas::recording::segments(path)
    } else {
        vec![path.to_owned()]
    };
    let size: u64 = files
        .iter()
        .map(|f| std::fs::metadata(f).map(|m| m.len()).unwrap_or(0))
        .sum();
    let segments = if files.len() > 1 {
        format!(" in {} segments", files.len())
    } else {
        String::new()
    };
    println!(
        "{}: {:.3} MB, {} messages{segments}",
        path.display(),
        size as f64 / 1e6,
        rec.entries.len()
    );
    let mut per: BTreeMap<&str, (usize, u64, u64, &str)> = BTreeMap::new();
    for e in &rec.entries {
        let p = per
            .entry(&e.topic)
            .or_insert((0, u64::MAX, 0, &e.schema_name));
        p.0 += 1;
        p.1 = p.1.min(e.header.log_time_ns);
        p.2 = p.2.max(e.header.log_time_ns);
    }
    println!(
        "{:<22} {:>8}  {:>10} {:>10}  schema",
        "channel", "messages", "from (s)", "to (s)"
    );
    for (topic, (n, lo, hi, schema)) in &per {
        println!(
            "{topic:<22} {n:>8}  {:>10.3} {:>10.3}  {schema}",
            *lo as f64 / 1e9,
            *hi as f64 / 1e9
        );
    }
    // a key the run record gave is not repeated from the summary
    let mut printed = std::collections::BTreeMap::new();
    if let Some(run) = rec.metadata.get("run") {
        for key in [
            "run_id",
            "scene_name",
            "scene_file",
            "seed",
            "coupler_version",
        ] {
            if let Some(v) = run.get(key) {
                println!("{key}: {}", schemas::terminal::shown(v));
                printed.insert(key.to_owned(), v.clone());
            }
        }
    }
    if let Some(summary) = rec.metadata.get("summary") {
        for (k, v) in summary {
            let shown = printed.get(k) == Some(v);
            if !shown
                && (k.ends_with("_version")
                    || k == "wall_s"
                    || k.ends_with("_cpu_s")
                    || k.starts_with("stats_latency"))
            {
                println!(
                    "{}: {}",
                    schemas::terminal::shown(k),
                    schemas::terminal::shown(v)
                );
            }
        }
    }
    println!(
        "attachments: {}",
        rec.attachments
            .keys()
            .cloned()
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}

/// Writes what survives of a damaged recording as a finished one.
pub fn recover(input: &Path, output: &Path) -> Result<()> {
    if output.exists() {
        anyhow::bail!(
            "{} exists: a recording is never overwritten; give another --out",
            output.display()
        );
    }
    let r = schemas::reader::recover(input, output)?;
    println!(
        "{} → {}: kept {} messages, {} metadata records, {} attachments; {} bytes at the end could not be used",
        input.display(),
        output.display(),
        r.messages,
        r.metadata,
        r.attachments,
        r.lost_bytes
    );
    Ok(())
}

/// A run's folder: each segment into `output` (a new folder), finished
/// ones copied, unfinished ones recovered; the scene beside them. The
/// input is not changed.
pub fn recover_folder(input: &Path, output: &Path) -> Result<()> {
    use anyhow::Context;
    // the segments in order, those after a missing one included
    let mut files: Vec<(usize, std::path::PathBuf)> = schemas::recording::segments(input)
        .into_iter()
        .enumerate()
        .collect();
    let whole = files.len();
    for stray in schemas::recording::stray_segments(input) {
        let index = stray
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_prefix("run.")?.strip_suffix(".mcap")?.parse().ok())
            .unwrap_or(usize::MAX);
        files.push((index, stray));
    }
    if files.is_empty() {
        anyhow::bail!(
            "{}: a folder without run.mcap: give a recording file, or a run's folder as `coupler live` writes it",
            input.display()
        );
    }
    if output.exists() {
        anyhow::bail!(
            "{} exists: a recording is never overwritten; give another --out",
            output.display()
        );
    }
    std::fs::create_dir_all(output).with_context(|| format!("creating {}", output.display()))?;
    // segments a killed writer had only just opened (nothing after them
    // but more of the same) hold nothing
    let written = files.len()
        - files
            .iter()
            .skip(1)
            .rev()
            .take_while(|(_, f)| schemas::reader::never_written(f))
            .count();
    // a segment that is missing or cannot be recovered is named, and the
    // ones after it are recovered all the same
    let mut left_out: Vec<String> = (whole..files.last().map_or(0, |(i, _)| *i))
        .filter(|i| !files.iter().any(|(j, _)| j == i))
        .map(|i| {
            format!(
                "{} (missing)",
                schemas::recording::segment_path(input, i).display()
            )
        })
        .collect();
    for (k, (index, f)) in files.iter().enumerate() {
        let to = schemas::recording::segment_path(output, *index);
        if k >= written {
            println!(
                "{}: empty (its writer was killed as it opened it): left out",
                schemas::terminal::shown_path(f)
            );
            continue;
        }
        if Recording::open(f).is_ok() {
            std::fs::copy(f, &to)
                .with_context(|| format!("copying {} to {}", f.display(), to.display()))?;
            println!(
                "{} → {}: finished, copied",
                schemas::terminal::shown_path(f),
                schemas::terminal::shown_path(&to)
            );
        } else if let Err(e) = recover(f, &to) {
            eprintln!(
                "coupler: {}: cannot be recovered: {}",
                schemas::terminal::shown_path(f),
                schemas::terminal::message(&format!("{e:#}"))
            );
            left_out.push(format!("{} ({e:#})", f.display()));
        }
    }
    let scene = input.join("scene.toml");
    if scene.is_file() {
        std::fs::copy(&scene, output.join("scene.toml"))
            .with_context(|| format!("copying {}", scene.display()))?;
    }
    if !left_out.is_empty() {
        anyhow::bail!(
            "{}: every segment that could be recovered is there, but not {}: the folder has a gap there",
            output.display(),
            left_out.join(", ")
        );
    }
    Ok(())
}
