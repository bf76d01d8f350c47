//! `coupler live`: start (or attach to) micro-dpm and macro-pbe, fit and feed
//! the kernel, and record every message of all three into one MCAP.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use schemas::bus::{Bus, Publisher, RawSubscriber, Sent, decode};
use schemas::checkpoint::Checkpointer;
use schemas::lifecycle::LifecyclePublisher;
use schemas::messages::{ClassCount, Lifecycle, LifecycleEvent, RunDescription, TopicCount};
use schemas::recording::{FileSink, RecordSink, RecordedMessage};
use schemas::scene::SceneSource;
use schemas::topics::{
    CHANNELS, COLLISION_GRID, COMPARISON, COUPLER_LIFECYCLE, KERNEL, LOG, MACRO_LIFECYCLE,
    MICRO_LIFECYCLE, Message, PSD, Process, RUN, STATS,
};

use coupler::estimators::comparison::compare;
use coupler::estimators::feed::Feeder;

mod acks;
mod bursts;
mod checkpoint;
mod handle;
mod peers;
mod recorder;
mod run_loop;
mod state;

use acks::*;
pub use checkpoint::CouplerState;
use checkpoint::*;
use handle::*;
use peers::*;
use recorder::*;
use run_loop::*;
use state::*;

/// How long the coupler waits for its peers to say their last word after it
/// has asked them to stop.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(2);

pub struct LiveArgs {
    pub scene: SceneSource,
    /// `--resume DIR`: go on with the killed run in DIR (its scene.toml is `scene`).
    pub resume: Option<PathBuf>,
    /// `--out`; `None`: a fresh folder under `runs/`, linked as `runs/latest`.
    pub out_dir: Option<PathBuf>,
    /// Replace an existing `run.mcap` in `out_dir`.
    pub force: bool,
    pub run_id: String,
    pub attach: bool,
    pub quiet: bool,
    /// `--split-size`, `--split-duration`.
    pub split: Split,
}

/// When the recording goes on in a new segment, as rosbag2 splits a bag:
/// after `max_bytes` of messages (their JSON, uncompressed) or
/// `max_duration_ns` of sim time in the current one.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Split {
    pub max_bytes: Option<u64>,
    pub max_duration_ns: Option<u64>,
}

/// The run folder's file that keeps a run's split, so that `--resume`
/// splits as the run began (as the scene keeps its policy).
const SPLIT_FILE: &str = "split.toml";

impl Split {
    fn is_none(&self) -> bool {
        self.max_bytes.is_none() && self.max_duration_ns.is_none()
    }

    /// The split of a run in `dir`: the command line's when it gives one
    /// (kept in the folder for later resumes), else, when resuming, the one
    /// the run was started with.
    fn for_run(given: Split, dir: &Path, resuming: bool) -> Result<Split> {
        let path = dir.join(SPLIT_FILE);
        if given.is_none() && resuming {
            return match std::fs::read_to_string(&path) {
                Ok(text) => toml::from_str(&text).with_context(|| {
                    format!("{}: not the split this run was started with; remove it to resume unsplit, or give --split-size / --split-duration", path.display())
                }),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Split::default()),
                Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
            };
        }
        if !given.is_none() {
            let text = toml::to_string(&given).context("writing the split")?;
            std::fs::write(&path, format!("# the recording's split (coupler live --split-size / --split-duration), kept for --resume\n{text}"))
                .with_context(|| format!("writing {}", path.display()))?;
        }
        Ok(given)
    }
}

/// How a run ended, for its closing lines.
#[derive(Clone, Copy)]
struct Ending {
    /// Stopped by Ctrl-C or SIGTERM.
    interrupted: bool,
    /// A complete checkpoint is there to go on from.
    resumable: bool,
}

/// Seconds for a message: to the microsecond, without float noise
/// (`1.015`, not `1.0150000000000001`).
fn seconds(t_s: f64) -> String {
    let r = (t_s * 1e6).round() / 1e6;
    format!("{r}")
}

/// The p-th percentile (0..=100) of `v`, nearest rank.
fn percentile(v: &mut [u64], p: f64) -> u64 {
    if v.is_empty() {
        return 0;
    }
    v.sort_unstable();
    let rank = ((p / 100.0) * v.len() as f64).ceil().max(1.0) as usize;
    v[rank.min(v.len()) - 1]
}

/// The run's Foxglove layout, `DIR/foxglove-layout.json`: the committed
/// one with the bed panel's camera fitted to the scene's bed, or without
/// the bed's panels for a well-mixed scene.
fn write_layout(dir: &std::path::Path, scene: &schemas::scene::Scene) -> Result<()> {
    use schemas::foxglove_layout::{LAYOUT_JSON, fitted_to_bed, without_bed};
    let layout = match scene.bed.as_ref() {
        Some(b) => fitted_to_bed([b.width_m, b.depth_m, b.height_m]),
        None => without_bed(),
    };
    let text = layout
        .map(|v| serde_json::to_string_pretty(&v).expect("a JSON value prints"))
        .unwrap_or_else(|| LAYOUT_JSON.to_owned());
    let path = dir.join(LAYOUT_FILE);
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))
}

/// The run's Foxglove layout in its folder.
pub const LAYOUT_FILE: &str = "foxglove-layout.json";

pub fn live(args: LiveArgs, stop: Arc<AtomicBool>) -> Result<ExitCode> {
    let wall = Instant::now();
    // the run id first (a second run with it fails here), then the folder:
    // nothing is written before both are known good
    let bus = Bus::new(Process::Coupler, &args.run_id, stop.clone())?;
    let (out, resume) = run_folder(&args)?;
    let segment = resume.as_ref().map_or(0, |r| r.segment);
    let mcap_path = schemas::recording::segment_path(&out.path, segment);
    // the children read the same scene text, so write it where they can
    let scene_path = out.path.join("scene.toml");
    if resume.is_none() {
        std::fs::write(&scene_path, &args.scene.text)
            .with_context(|| format!("writing {}", scene_path.display()))?;
        write_layout(&out.path, &args.scene.scene)?;
    }
    if let Some(r) = &resume
        && !args.quiet
    {
        eprintln!(
            "coupler: resuming {} from checkpoint {} (the bed at t = {} s, {} statistics windows done); recording into {}",
            out.path.display(),
            r.name,
            seconds(r.micro_t_s),
            r.coupler.windows_done,
            mcap_path.display()
        );
    }
    let mut args = args;
    args.split = Split::for_run(args.split, &out.path, resume.is_some())?;
    let mut rec = open_recorder(&args, &out.path, segment, resume.as_ref())?;
    let checkpoints = (args.scene.scene.time.checkpoint_every_s > 0.0 || resume.is_some())
        .then(|| out.path.join(schemas::checkpoint::DIR_NAME));
    let result = run_loop(
        &args,
        &bus,
        &scene_path,
        &mut rec,
        &stop,
        checkpoints.clone(),
        resume,
    );
    if result.is_ok()
        && let Some(dir) = &checkpoints
    {
        schemas::checkpoint::remove_unfinished(dir);
    }
    let (code, state) = match result {
        Ok((code, state)) => (Ok(code), Some(state)),
        Err(e) => (schemas::signals::unless_interrupted(Err(e), &stop), None),
    };
    let ending = Ending {
        interrupted: stop.load(Ordering::Relaxed),
        resumable: checkpoints
            .as_deref()
            .is_some_and(|d| !schemas::checkpoint::complete(d).is_empty()),
    };
    let summary = summarise(&args, &rec, state, wall, &out.path, ending);
    rec.finish(summary)?;
    if !args.quiet {
        let last = rec.segments.as_ref().map_or(segment, |s| s.index);
        if last == 0 {
            eprintln!("coupler: recording finished: {}", mcap_path.display());
        } else {
            eprintln!(
                "coupler: recording finished: {} (segments run.mcap to run.{last}.mcap: give the folder to the readers)",
                out.path.display()
            );
        }
    }
    code
}

/// The run's folder: the one resumed (its recording cut back to the
/// checkpoint), or a new one (refused if it holds a recording, unless
/// `--force`).
fn run_folder(
    args: &LiveArgs,
) -> Result<(
    crate::commands::out_dir::OutDir,
    Option<crate::commands::resume::Resume>,
)> {
    Ok(match &args.resume {
        Some(dir) => {
            let out = crate::commands::out_dir::OutDir::existing(dir)?;
            let r = crate::commands::resume::prepare(&out.path, &args.scene.text)?;
            (out, Some(r))
        }
        None => (
            crate::commands::out_dir::OutDir::prepare(
                args.out_dir.as_deref(),
                args.force,
                &args.scene.scene.scene.name,
            )?,
            None,
        ),
    })
}

/// The recorder on the run's first (or, resumed, next) segment, with the
/// run's metadata; split into segments if the options ask for it.
fn open_recorder(
    args: &LiveArgs,
    dir: &Path,
    segment: usize,
    resume: Option<&crate::commands::resume::Resume>,
) -> Result<Recorder> {
    let scene = &args.scene.scene;
    let mut run_meta = BTreeMap::new();
    run_meta.insert("run_id".into(), args.run_id.clone());
    run_meta.insert("scene_name".into(), scene.scene.name.clone());
    run_meta.insert("scene_file".into(), args.scene.display_name());
    run_meta.insert("scene".into(), args.scene.text.clone());
    run_meta.insert("seed".into(), scene.scene.seed.to_string());
    run_meta.insert("coupler_version".into(), schemas::VERSION.into());
    if let Some(r) = resume {
        run_meta.insert("resumed_from".into(), r.name.clone());
    }
    let mut segments = Segments {
        split: args.split,
        dir: dir.to_path_buf(),
        index: segment,
        run_meta,
        scene_text: args.scene.text.clone(),
        bytes: 0,
        start_ns: None,
        older: Vec::new(),
        latest_ns: BTreeMap::new(),
    };
    let mut rec = Recorder::new(segments.open(segment)?);
    if args.split.max_bytes.is_some() || args.split.max_duration_ns.is_some() {
        rec.segments = Some(segments);
    }
    Ok(rec)
}

/// The recording's closing `summary` metadata (wall time, counts per
/// channel, versions, latency, CPU), said on stderr as the closing lines
/// unless `--quiet`.
fn summarise(
    args: &LiveArgs,
    rec: &Recorder,
    state: Option<RunState>,
    wall: Instant,
    dir: &Path,
    ending: Ending,
) -> BTreeMap<String, String> {
    let mut summary = BTreeMap::new();
    summary.insert(
        "wall_s".into(),
        format!("{:.3}", wall.elapsed().as_secs_f64()),
    );
    for (topic, n) in &rec.counts {
        summary.insert(format!("recorded{topic}"), n.to_string());
    }
    let Some(mut s) = state else {
        return summary;
    };
    for (p, v) in &s.versions {
        summary.insert(format!("{p}_version"), v.clone());
    }
    let p50 = percentile(&mut s.stats_latency_ns, 50.0);
    let p99 = percentile(&mut s.stats_latency_ns, 99.0);
    summary.insert(
        "stats_latency_p50_us".into(),
        format!("{:.1}", p50 as f64 / 1e3),
    );
    summary.insert(
        "stats_latency_p99_us".into(),
        format!("{:.1}", p99 as f64 / 1e3),
    );
    let (own_cpu, children_cpu) = (schemas::cpu_time::own_s(), schemas::cpu_time::children_s());
    summary.insert("coupler_cpu_s".into(), format!("{own_cpu:.3}"));
    summary.insert("children_cpu_s".into(), format!("{children_cpu:.3}"));
    if !args.quiet && ending.interrupted {
        let d = dir.display();
        eprintln!(
            "coupler: interrupted at t = {} s after {} statistics windows, in {:.1} s wall; the recording is finished and holds everything published until then: {d}",
            seconds(s.sim_time_s),
            s.windows_seen,
            wall.elapsed().as_secs_f64(),
        );
        if ending.resumable {
            eprintln!("coupler: go on from its last checkpoint with `coupler live --resume {d}`");
        } else {
            eprintln!(
                "coupler: no checkpoint was complete, so it cannot be resumed (`time.checkpoint_every_s` sets how often a run writes one); a new run goes into another folder"
            );
        }
    } else if !args.quiet {
        eprintln!(
            "coupler: {} windows to t = {} s in {:.3} s wall; statistics-window latency p50 {:.1} µs, p99 {:.1} µs",
            s.windows_seen,
            seconds(s.sim_time_s),
            wall.elapsed().as_secs_f64(),
            p50 as f64 / 1e3,
            p99 as f64 / 1e3
        );
        if args.attach {
            // the peers are not the coupler's children: their time is
            // their own to say
            eprintln!(
                "coupler: CPU time: coupler {own_cpu:.2} s (the attached peers' own is not counted here)"
            );
        } else {
            eprintln!(
                "coupler: CPU time: coupler {own_cpu:.2} s, micro-dpm and macro-pbe {children_cpu:.2} s"
            );
        }
        if let Some(e) = &s.last_estimates {
            eprintln!(
                "coupler: at the end: {}",
                schemas::terminal::message(&e.to_string())
            );
        }
        let layout_note = if args.scene.scene.bed.is_some() {
            "its bed camera fitted to this bed"
        } else {
            "a well-mixed scene's: no bed panels"
        };
        let dir = dir.display();
        eprintln!(
            "coupler: next: `coupler report {dir}` (figures into {dir}/report), or open the recording in Foxglove with the layout {dir}/{LAYOUT_FILE} ({layout_note})"
        );
    }
    summary
}

/// The run's progress line: it fits 80 columns (see the test).
const PROGRESS: &str = "{bar:20} sim {pos}/{len} ms, {elapsed_precise} elapsed, ~{left} left";

/// The time left at the pace of the whole attempt so far: elapsed × (len −
/// pos) / (pos − start). indicatif's own estimate weighs the last seconds,
/// and a bed's sim time comes a window at a time, so it swung by 2×
/// between windows; the whole attempt's pace moves slowly.
fn time_left(
    start_ms: u64,
) -> impl Fn(&indicatif::ProgressState, &mut dyn std::fmt::Write) + Clone {
    move |state, w| {
        let _ = match seconds_left(
            state.elapsed().as_secs_f64(),
            state.pos(),
            state.len().unwrap_or(0),
            start_ms,
        ) {
            Some(s) => write!(w, "{:02}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60),
            None => w.write_str("--:--:--"),
        };
    }
}

/// [`time_left`]'s arithmetic, s; None before the attempt has moved.
fn seconds_left(elapsed_s: f64, pos: u64, len: u64, start: u64) -> Option<u64> {
    let done = pos.checked_sub(start).filter(|&d| d > 0)?;
    let left = len.saturating_sub(pos);
    Some((elapsed_s * left as f64 / done as f64).round() as u64)
}

fn progress_bar(quiet: bool, end_s: f64, start_s: f64) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(
        Some((end_s * 1000.0) as u64),
        if quiet {
            ProgressDrawTarget::hidden()
        } else {
            // a few redraws a second: 20 (the default) cost the coupler
            // seconds of CPU over a long run
            ProgressDrawTarget::stderr_with_hz(4)
        },
    );
    let start_ms = (start_s * 1000.0) as u64;
    bar.set_style(
        ProgressStyle::with_template(PROGRESS)
            .map(|s| s.with_key("left", time_left(start_ms)))
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_position(start_ms);
    bar
}

#[cfg(test)]
mod tests {
    use super::*;
    use schemas::recording::MemorySink;
    use schemas::topics::STATS;

    fn sent(sequence: u64) -> Sent {
        let w = schemas::messages::StatsWindow {
            window: sequence as u32,
            t0_s: 0.0,
            t1_s: 1.0,
            counts_t0: vec![],
            merges: vec![],
            pairs: vec![],
            counts_t1: vec![],
            bed_volume_m3: 1.0,
            mean_bed_height_m: 1.0,
            pressure_drop_pa: 0.0,
            events: 0,
            wall_s: 0.0,
            cpu_s: 0.0,
        };
        Sent {
            header: schemas::bus::WireHeader {
                sequence,
                log_time_ns: sequence,
                publish_time_ns: 0,
            },
            postcard: schemas::bus::encode(&w).unwrap(),
        }
    }

    /// The line at its widest (a 30 s run past 10 hours) fits 80 columns.
    #[test]
    fn the_progress_line_fits_80_columns() {
        let line = PROGRESS
            .replace("{bar:20}", &"#".repeat(20))
            .replace("{pos}/{len}", "29999/30000")
            .replace("{elapsed_precise}", "10:59:59")
            .replace("{left}", "99:59:59");
        assert!(line.chars().count() <= 80, "{line}");
    }

    /// The time left is the whole attempt's pace: half-way after 60 s, 60 s
    /// more; a resumed attempt counts from where it began, not from 0; it
    /// says nothing before the attempt has moved.
    #[test]
    fn the_time_left_is_the_whole_attempts_pace() {
        assert_eq!(seconds_left(60.0, 15_000, 30_000, 0), Some(60));
        // resumed at 10 s of 30: 5 s of sim in 20 s of wall, 15 s to go
        assert_eq!(seconds_left(20.0, 15_000, 30_000, 10_000), Some(60));
        assert_eq!(seconds_left(5.0, 10_000, 30_000, 10_000), None);
        assert_eq!(seconds_left(5.0, 30_000, 30_000, 0), Some(0));
    }

    /// A jump in a channel's sequence numbers is reported (and logged in
    /// the recording); a gapless channel is not.
    #[test]
    fn a_lost_message_is_reported_as_a_gap() {
        let mut rec = Recorder::new(Box::new(MemorySink::default()));
        let stats = STATS.channel();
        for s in [0, 1, 2] {
            rec.record(stats, &sent(s)).unwrap();
        }
        assert!(rec.gaps.is_empty());
        rec.record(stats, &sent(5)).unwrap();
        assert_eq!(rec.gaps.len(), 1, "{:?}", rec.gaps);
        assert!(rec.gaps[0].contains("2 message(s) lost") && rec.gaps[0].contains("/micro/stats"));
        // and the run fails for it (the coupler exits non-zero with this)
        let e = run_loop::outcome(None, &rec.gaps).unwrap_err().to_string();
        assert!(
            e.contains("the recording has gaps") && e.contains("/micro/stats"),
            "{e}"
        );
        assert!(run_loop::outcome(None, &[]).is_ok());
        assert_eq!(rec.counts.get(LOG.name), Some(&1));
    }
}
