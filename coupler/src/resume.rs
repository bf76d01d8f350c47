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

use crate::live::CouplerState;

/// A run ready to go on.
pub struct Resume {
    /// The boundary's folder (`DIR/checkpoints/w000012`).
    pub boundary: PathBuf,
    /// Its name (`w000012`).
    pub name: String,
    pub coupler: Checkpoint<CouplerState>,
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
        let coupler: Checkpoint<CouplerState> = checkpoint::read(&boundary, Process::Coupler, hash)?;
        let mut cut = BTreeMap::new();
        for h in [
            checkpoint::read_header(&boundary, Process::Micro, hash)?,
            checkpoint::read_header(&boundary, Process::Macro, hash)?,
            coupler.header.clone(),
        ] {
            for c in h.published {
                cut.insert(c.topic, c.count);
            }
        }
        match cut_recording(dir, &cut) {
            Ok(segment) => {
                for r in &refusals {
                    eprintln!("coupler: {r}");
                }
                return Ok(Resume {
                    boundary,
                    name,
                    coupler,
                    cut,
                    segment,
                });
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

/// A run whose coupler said `finished` has nothing left to do.
fn refuse_finished(dir: &Path) -> Result<()> {
    let Some(last) = segments(dir).pop() else {
        return Ok(());
    };
    // an unfinished segment (the usual case: killed) cannot hold the end
    let Ok(rec) = Recording::open(&last) else {
        return Ok(());
    };
    let finished = rec
        .messages(schemas::topics::COUPLER_LIFECYCLE)?
        .iter()
        .any(|(_, l)| l.event == schemas::messages::LifecycleEvent::Finished);
    if finished {
        bail!(
            "{}: this run finished; there is nothing to resume (its recording is {})",
            dir.display(),
            dir.display()
        );
    }
    Ok(())
}

/// Messages per channel in finished segments.
fn count(files: &[PathBuf]) -> Result<BTreeMap<String, u64>> {
    let mut n = BTreeMap::new();
    for f in files {
        for e in Recording::open(f)?.entries {
            *n.entry(e.topic).or_default() += 1;
        }
    }
    Ok(n)
}

/// Rewrites the last segment with the messages before `cut` (keeping the
/// original in `interrupted/`); returns the index of the next segment.
/// Refuses (changing nothing) when a data channel's messages before the
/// cut are not all there.
fn cut_recording(dir: &Path, cut: &BTreeMap<String, u64>) -> Result<usize> {
    finish_interrupted_cut(dir)?;
    let files = segments(dir);
    let Some(last) = files.last().cloned() else {
        bail!("{} holds no run.mcap", dir.display());
    };
    let index = files.len() - 1;
    let before = count(&files[..index])?;
    // what survives of the last segment, as a finished file to read
    let salvaged = dir.join(".resume-salvaged.mcap");
    schemas::reader::recover(&last, &salvaged)?;
    let rec = Recording::open(&salvaged);
    let _ = std::fs::remove_file(&salvaged);
    let rec = rec?;
    let mut kept: Vec<RecordedMessage> = Vec::new();
    let mut next: BTreeMap<String, u64> = before.clone();
    for e in rec.entries {
        let limit = cut.get(&e.topic).copied().unwrap_or(0);
        if e.header.sequence >= limit {
            continue;
        }
        let Some(channel) = schemas::topics::channel(&e.topic) else {
            continue;
        };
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
        kept.push(RecordedMessage {
            topic: channel.topic,
            header: e.header,
            json: e.json,
        });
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
    // the cut segment under a temporary name, then the original moved
    // aside and the cut one put in its place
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
    for m in kept {
        out.message(m)?;
    }
    out.finish()?;
    let aside = dir.join("interrupted");
    std::fs::create_dir_all(&aside).with_context(|| format!("creating {}", aside.display()))?;
    let name = last
        .file_name()
        .ok_or_else(|| anyhow!("{}: no file name", last.display()))?
        .to_string_lossy()
        .into_owned();
    let kept_as = (1..)
        .map(|n| aside.join(format!("{}.attempt{n}.mcap", name.trim_end_matches(".mcap"))))
        .find(|p| !p.exists())
        .expect("a free name");
    std::fs::rename(&last, &kept_as)
        .with_context(|| format!("moving {} to {}", last.display(), kept_as.display()))?;
    std::fs::rename(&tmp, &last)
        .with_context(|| format!("moving {} to {}", tmp.display(), last.display()))?;
    Ok(index + 1)
}

/// A resume killed between moving a segment aside and putting its cut
/// copy in place left the copy under its temporary name: put it in place
/// (a copy beside its still present original is unfinished work: removed).
fn finish_interrupted_cut(dir: &Path) -> Result<()> {
    let n = segments(dir).len();
    for index in [n, n.saturating_sub(1)] {
        let tmp = dir.join(format!(".resume-cut.{index}.mcap"));
        if !tmp.exists() {
            continue;
        }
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
