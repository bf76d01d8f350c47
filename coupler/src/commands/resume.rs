//! `coupler live --resume DIR`: where a killed run starts again.
//!
//! The newest complete checkpoint boundary (see [`schemas::checkpoint`])
//! whose messages the recording holds is taken. Its three headers say how
//! many messages each channel had carried at the boundary: the cut. The
//! recording's last segment (the one being written when the run died,
//! unfinished if it was killed) is rewritten, finished, with the messages
//! before the cut; the original is kept in `DIR/interrupted/`. The resumed
//! run records into the next segment, its sequence numbers going on from
//! the cut, so that the segments read as one gapless recording. What the
//! dead run recorded after the cut is made again, identically.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use schemas::checkpoint::{self, Checkpoint};
use schemas::reader::Recording;
use schemas::recording::{McapFile, RecordSink, RecordedMessage, segment_path, segments};
use schemas::topics::{CHANNELS, Process};

use crate::commands::live::CouplerState;

/// A run ready to go on.
pub struct Resume {
    /// The boundary's folder (`DIR/checkpoints/w000012`).
    pub boundary: PathBuf,
    /// Its name (`w000012`).
    pub name: String,
    pub coupler: Checkpoint<CouplerState>,
    /// The micro side's sim time at the boundary, s (where the bed goes
    /// on; the coupler's own clock is the last window's end).
    pub micro_t_s: f64,
    /// Messages per channel before the boundary.
    pub cut: BTreeMap<String, u64>,
    /// The segment the resumed run writes.
    pub segment: usize,
}

/// Channels whose messages must all be in the recording up to the cut.
/// Lifecycle and log lines tell the story of each attempt and are not
/// made again identically (heartbeats come by the wall clock); they are
/// cut like the rest, but a shortfall there does not refuse a boundary.
fn is_data(topic: &str) -> bool {
    !topic.ends_with("/lifecycle") && topic != schemas::topics::LOG.name
}

/// Finds the boundary to resume from and cuts the recording there.
pub fn prepare(dir: &Path, scene_text: &str) -> Result<Resume> {
    refuse_finished(dir)?;
    let checkpoints = dir.join(checkpoint::DIR_NAME);
    let hash = checkpoint::scene_hash(scene_text);
    let boundaries = checkpoint::complete(&checkpoints);
    if boundaries.is_empty() {
        return Err(checkpoint::CheckpointError::NoComplete { dir: checkpoints }.into());
    }
    let mut refusals = Vec::new();
    for (_, boundary) in boundaries.into_iter().rev() {
        let name = boundary
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        // a damaged file (its length or checksum off) refuses its boundary
        // alone: the one before it may be whole
        let read = || -> Result<_, checkpoint::CheckpointError> {
            checkpoint::verify(&boundary, hash)?;
            let coupler: Checkpoint<CouplerState> =
                checkpoint::read(&boundary, Process::Coupler, hash)?;
            let mut cut = BTreeMap::new();
            let micro = checkpoint::read_header(&boundary, Process::Micro, hash)?;
            let micro_t_s = micro.t_s;
            for h in [
                micro,
                checkpoint::read_header(&boundary, Process::Macro, hash)?,
                coupler.header.clone(),
            ] {
                for c in h.published {
                    cut.insert(c.topic, c.count);
                }
            }
            Ok((coupler, micro_t_s, cut))
        };
        let (coupler, micro_t_s, cut) = match read() {
            Ok(read) => read,
            Err(why) => {
                refusals.push(format!("checkpoint {name} not used: {why}"));
                continue;
            }
        };
        match cut_recording(dir, &cut) {
            Ok(segment) => {
                for r in &refusals {
                    eprintln!("coupler: {r}");
                }
                return Ok(Resume {
                    boundary,
                    name,
                    coupler,
                    micro_t_s,
                    cut,
                    segment,
                });
            }
            // a disk that cannot take the cut recording is no checkpoint's
            // fault: an older one would fail the same way
            Err(why)
                if why
                    .downcast_ref::<schemas::reader::ReadError>()
                    .is_some_and(|e| matches!(e, schemas::reader::ReadError::Write { .. })) =>
            {
                bail!(
                    "cannot resume {}: {why}; free some space and resume again",
                    dir.display()
                )
            }
            Err(why) => refusals.push(format!("checkpoint {name} not used: {why}")),
        }
    }
    bail!(
        "no checkpoint in {} matches the recording: {}",
        checkpoints.display(),
        refusals.join("; ")
    )
}

/// Whether the run in `dir` ended: its last segment holds the coupler's
/// `finished` (an unfinished segment, the usual case of a killed run,
/// cannot hold it).
pub fn run_finished(dir: &Path) -> bool {
    let Some(last) = segments(dir).pop() else {
        return false;
    };
    let Ok(rec) = Recording::open(&last) else {
        return false;
    };
    rec.messages(schemas::topics::COUPLER_LIFECYCLE)
        .is_ok_and(|m| {
            m.iter()
                .any(|(_, l)| l.event == schemas::messages::LifecycleEvent::Finished)
        })
}

/// A run whose coupler said `finished` has nothing left to do.
fn refuse_finished(dir: &Path) -> Result<()> {
    if run_finished(dir) {
        bail!(
            "{}: this run finished; there is nothing to resume (its recording is {})",
            dir.display(),
            dir.display()
        );
    }
    Ok(())
}

/// A segment as it can be read: a finished one directly, an unfinished
/// one (its writer killed) through what survives of it. Also whether it
/// was unfinished.
fn read_segment(dir: &Path, path: &Path) -> Result<(Recording, bool)> {
    match Recording::open(path) {
        Ok(r) => Ok((r, false)),
        Err(_) => {
            let salvaged = dir.join(".resume-salvaged.mcap");
            if let Err(e) = schemas::reader::recover(path, &salvaged) {
                // a partial copy (a full disk) takes no space
                let _ = std::fs::remove_file(&salvaged);
                return Err(e.into());
            }
            let r = Recording::open(&salvaged);
            let _ = std::fs::remove_file(&salvaged);
            Ok((r?, true))
        }
    }
}

/// Rewrites every segment that holds messages from at or after `cut`, or
/// is unfinished, with the messages before it (the originals kept in
/// `interrupted/`); returns the index of the next segment. Refuses
/// (changing nothing) when a data channel's messages before the cut are
/// not all there, without gaps.
fn cut_recording(dir: &Path, cut: &BTreeMap<String, u64>) -> Result<usize> {
    finish_interrupted_cut(dir)?;
    let mut files = segments(dir);
    // segments the dead run had only just opened hold nothing: aside
    while files.len() > 1
        && files
            .last()
            .is_some_and(|f| schemas::reader::never_written(f))
    {
        let last = files.pop().expect("checked");
        move_aside(dir, &last)?;
    }
    if files.is_empty() {
        bail!("{} holds no run.mcap", dir.display());
    }
    let before_cut = |topic: &str, sequence: u64| sequence < cut.get(topic).copied().unwrap_or(0);
    let mut parts = Vec::new();
    let mut next: BTreeMap<String, u64> = BTreeMap::new();
    for f in &files {
        let (rec, unfinished) = read_segment(dir, f)?;
        let past = rec
            .entries
            .iter()
            .any(|e| !before_cut(&e.topic, e.header.sequence));
        for e in rec
            .entries
            .iter()
            .filter(|e| before_cut(&e.topic, e.header.sequence))
        {
            let at = next.entry(e.topic.clone()).or_default();
            if is_data(&e.topic) && e.header.sequence != *at {
                bail!(
                    "{} on {} is followed by sequence {} (the recording has a gap before the checkpoint)",
                    at.saturating_sub(1),
                    e.topic,
                    e.header.sequence
                );
            }
            *at = e.header.sequence + 1;
        }
        parts.push((f.clone(), rec, unfinished || past));
    }
    for c in CHANNELS.iter().filter(|c| is_data(c.topic)) {
        let want = cut.get(c.topic).copied().unwrap_or(0);
        let have = next.get(c.topic).copied().unwrap_or(0);
        if have < want {
            bail!(
                "the recording holds {have} of the {want} messages on {} before it (the run died before they were recorded)",
                c.topic
            );
        }
    }
    for (index, (path, rec, rewrite)) in parts.into_iter().enumerate() {
        if rewrite {
            rewrite_segment(dir, index, &path, rec, &before_cut)?;
        }
    }
    Ok(files.len())
}

/// Segment `index` (at `path`, read as `rec`) rewritten with the messages
/// `keep` says, under a temporary name; then the original moved to
/// `interrupted/` and the copy put in its place.
fn rewrite_segment(
    dir: &Path,
    index: usize,
    path: &Path,
    rec: Recording,
    keep: &dyn Fn(&str, u64) -> bool,
) -> Result<()> {
    let tmp = dir.join(format!(".resume-cut.{index}.mcap"));
    let mut out = McapFile::create(&tmp)?;
    for (name, entries) in rec.metadata {
        out.metadata(&name, entries)?;
    }
    for (name, data) in rec.attachments {
        let media = if name.ends_with(".toml") {
            "application/toml"
        } else {
            "application/octet-stream"
        };
        out.attachment(&name, media, data)?;
    }
    for e in rec.entries {
        let Some(channel) = schemas::topics::channel(&e.topic) else {
            continue;
        };
        if keep(&e.topic, e.header.sequence) {
            out.message(RecordedMessage {
                topic: channel.topic,
                header: e.header,
                json: e.json,
            })?;
        }
    }
    out.finish()?;
    move_aside(dir, path)?;
    std::fs::rename(&tmp, path)
        .with_context(|| format!("moving {} to {}", tmp.display(), path.display()))?;
    Ok(())
}

/// Moves a segment of a dead run to `interrupted/` (kept, never read as
/// part of the recording). One its killed writer left unfinished is kept
/// finished (what survives of it, as `coupler recover` writes it), so that
/// Foxglove and every reader open it; when nothing can be recovered (or
/// there is no room for the copy) it is kept as it was. A segment that
/// holds no message (begun, nothing yet published into it) is removed.
fn move_aside(dir: &Path, path: &Path) -> Result<()> {
    if schemas::reader::never_written(path) && std::fs::metadata(path).is_ok_and(|m| m.len() <= 8) {
        // opened by the killed writer and nothing more (at most its
        // magic): there is nothing to keep
        return std::fs::remove_file(path).with_context(|| format!("removing {}", path.display()));
    }
    let aside = dir.join("interrupted");
    std::fs::create_dir_all(&aside).with_context(|| format!("creating {}", aside.display()))?;
    let name = path
        .file_name()
        .ok_or_else(|| anyhow!("{}: no file name", path.display()))?
        .to_string_lossy()
        .into_owned();
    let kept_as = (1..)
        .map(|n| {
            aside.join(format!(
                "{}.attempt{n}.mcap",
                name.trim_end_matches(".mcap")
            ))
        })
        .find(|p| !p.exists())
        .expect("a free name");
    let remove =
        |p: &Path| std::fs::remove_file(p).with_context(|| format!("removing {}", p.display()));
    match Recording::open(path) {
        // a segment its writer had begun (header, channels, scene) when
        // the run died, no message in it yet: nothing to keep, and a
        // file with an empty timeline would only puzzle Foxglove
        Ok(r) if r.entries.is_empty() => return remove(path),
        Ok(_) => {}
        Err(_) => {
            let tmp = aside.join(".recovering.mcap");
            match schemas::reader::recover(path, &tmp) {
                Ok(r) if r.messages == 0 => {
                    remove(&tmp)?;
                    return remove(path);
                }
                Ok(_) => {
                    std::fs::rename(&tmp, &kept_as).with_context(|| {
                        format!("moving {} to {}", tmp.display(), kept_as.display())
                    })?;
                    return remove(path);
                }
                Err(_) => {
                    let _ = std::fs::remove_file(&tmp);
                }
            }
        }
    }
    std::fs::rename(path, &kept_as)
        .with_context(|| format!("moving {} to {}", path.display(), kept_as.display()))
}

/// A resume killed between moving a segment aside and putting its cut
/// copy in place left the copy under its temporary name: put it in place
/// (a copy beside its still present original is unfinished work: removed).
fn finish_interrupted_cut(dir: &Path) -> Result<()> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    for tmp in entries.filter_map(|e| e.ok()).map(|e| e.path()) {
        let Some(index) = tmp
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_prefix(".resume-cut."))
            .and_then(|n| n.strip_suffix(".mcap"))
            .and_then(|n| n.parse::<usize>().ok())
        else {
            continue;
        };
        let target = segment_path(dir, index);
        if target.exists() {
            std::fs::remove_file(&tmp).with_context(|| format!("removing {}", tmp.display()))?;
        } else {
            std::fs::rename(&tmp, &target)
                .with_context(|| format!("moving {} to {}", tmp.display(), target.display()))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use schemas::bus::WireHeader;
    use schemas::topics::STATS;

    /// A segment as a killed writer leaves it: scene and metadata written
    /// and flushed, `messages` messages, no summary.
    fn killed_segment(path: &Path, messages: u64) {
        let mut f = McapFile::create(path).unwrap();
        f.attachment("scene.toml", "application/toml", b"[time]\n".to_vec())
            .unwrap();
        f.metadata("run", BTreeMap::new()).unwrap();
        for k in 0..messages {
            f.message(RecordedMessage {
                topic: STATS.name,
                header: WireHeader {
                    sequence: k,
                    log_time_ns: 1_000 + k,
                    publish_time_ns: 0,
                },
                json: b"{}".to_vec(),
            })
            .unwrap();
        }
        f.flush().unwrap();
        // killed: the writer never finishes
        std::mem::forget(f);
    }

    /// A killed attempt's segment with messages is kept finished in
    /// `interrupted/`; one begun with none in it yet is dropped (an empty
    /// timeline is nothing to keep).
    #[test]
    fn a_killed_segment_is_kept_finished_unless_it_holds_no_message() {
        let dir = std::env::temp_dir().join(format!("coupler-move-aside-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let (full, empty) = (segment_path(&dir, 3), segment_path(&dir, 4));
        killed_segment(&full, 2);
        killed_segment(&empty, 0);
        assert!(
            Recording::open(&full).is_err(),
            "the test's segment is unfinished"
        );
        move_aside(&dir, &full).unwrap();
        move_aside(&dir, &empty).unwrap();
        assert!(!full.exists() && !empty.exists());
        let kept: Vec<PathBuf> = std::fs::read_dir(dir.join("interrupted"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        assert_eq!(kept.len(), 1, "{kept:?}");
        assert!(kept[0].ends_with("run.3.attempt1.mcap"), "{kept:?}");
        assert_eq!(Recording::open(&kept[0]).unwrap().entries.len(), 2);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
