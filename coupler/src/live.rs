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

use coupler::comparison::compare;
use coupler::feed::Feeder;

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
#[derive(Debug, Clone, Copy, Default)]
pub struct Split {
    pub max_bytes: Option<u64>,
    pub max_duration_ns: Option<u64>,
}

/// A recording split into segments: where the next one goes and what
/// each begins with.
struct Segments {
    split: Split,
    dir: PathBuf,
    /// The segment being written.
    index: usize,
    run_meta: BTreeMap<String, String>,
    scene_text: String,
    /// Message bytes in the segment, and its first message's sim time.
    bytes: u64,
    start_ns: Option<u64>,
}

impl Segments {
    /// Whether `json_len` bytes at `log_time_ns` go into a new segment.
    fn full(&self, json_len: usize, log_time_ns: u64) -> bool {
        if self.bytes == 0 {
            return false;
        }
        self.split
            .max_bytes
            .is_some_and(|m| self.bytes + json_len as u64 > m)
            || match (self.split.max_duration_ns, self.start_ns) {
                (Some(d), Some(t0)) => log_time_ns >= t0.saturating_add(d),
                _ => false,
            }
    }

    /// Opens the segment `index` and writes its metadata and attachment.
    fn open(&mut self, index: usize) -> Result<Box<dyn RecordSink>> {
        self.index = index;
        self.bytes = 0;
        self.start_ns = None;
        let path = schemas::recording::segment_path(&self.dir, index);
        let mut sink: Box<dyn RecordSink> = Box::new(FileSink::create(&path)?);
        let mut meta = self.run_meta.clone();
        meta.insert("segment".into(), index.to_string());
        sink.metadata("run", meta)?;
        sink.attachment(
            "scene.toml",
            "application/toml",
            self.scene_text.clone().into_bytes(),
        )?;
        Ok(sink)
    }
}

/// A child process of the run.
struct Peer {
    process: Process,
    child: Child,
}

fn sibling_binary(name: &str) -> Result<PathBuf> {
    let me = std::env::current_exe().context("locating the coupler binary")?;
    let path = me.with_file_name(name);
    if path.exists() {
        Ok(path)
    } else {
        bail!(
            "{} not found next to the coupler; build all three with `cargo build --release` (or use --attach and start it by hand)",
            path.display()
        )
    }
}

/// Starts a peer. Its stderr stays the terminal's (a pipe through the
/// coupler would die with the coupler, and the survivors' last words with
/// it); what it says on its lifecycle channel goes into the recording's
/// foxglove.Log.
fn spawn(
    process: Process,
    scene: &SceneSource,
    run_id: &str,
    scene_path: &Path,
    checkpoint_args: &[std::ffi::OsString],
) -> Result<Peer> {
    let bin = sibling_binary(process.name())?;
    let child = Command::new(&bin)
        .arg("run")
        .arg(scene_path)
        .arg("--run-id")
        .arg(run_id)
        .args(checkpoint_args)
        .env("FBAGG_CHILD", "1")
        .stdin(Stdio::null())
        .spawn()
        .with_context(|| {
            format!(
                "starting {} for scene {}",
                bin.display(),
                scene.display_name()
            )
        })?;
    Ok(Peer { process, child })
}

fn interrupt(peers: &mut [Peer]) {
    for p in peers.iter() {
        // SAFETY: plain kill(2) on a child pid we own.
        unsafe {
            libc::kill(p.child.id() as libc::pid_t, libc::SIGINT);
        }
    }
}

/// The recorder and every publication of the coupler go through here, so
/// that what it sends is recorded exactly as sent.
struct Recorder {
    sink: Box<dyn RecordSink>,
    counts: BTreeMap<&'static str, u64>,
    /// Latest sim time recorded, ns: record-only channels are stamped with it.
    t_ns: u64,
    /// The sequence number each channel's next message must carry.
    next_sequence: BTreeMap<&'static str, u64>,
    /// Sequence gaps seen (messages lost on the way): each a sentence.
    gaps: Vec<String>,
    /// How the recording is split, when it is.
    segments: Option<Segments>,
}

impl Recorder {
    fn new(sink: Box<dyn RecordSink>) -> Self {
        Recorder {
            segments: None,
            sink,
            counts: BTreeMap::new(),
            t_ns: 0,
            next_sequence: BTreeMap::new(),
            gaps: Vec::new(),
        }
    }

    /// Records `msg` on a channel that only the recording has (Foxglove's
    /// native types); its sequence numbers count from 0 like any other.
    fn record_local<M: Message>(
        &mut self,
        topic: schemas::topics::Topic<M>,
        log_time_ns: u64,
        msg: &M,
    ) -> Result<()> {
        let channel = topic.channel();
        let sequence = self.counts.get(channel.topic).copied().unwrap_or(0);
        let sent = Sent {
            header: schemas::bus::WireHeader {
                sequence,
                log_time_ns,
                publish_time_ns: schemas::wall_clock_ns(),
            },
            postcard: schemas::bus::encode(msg)
                .map_err(|e| anyhow!("encoding {}: {e}", channel.topic))?,
        };
        self.record(channel, &sent)
    }

    /// A foxglove.Log line from `process` at the latest sim time.
    fn log(&mut self, process: &str, level: u8, message: &str) -> Result<()> {
        let log = schemas::foxglove::Log {
            timestamp: schemas::foxglove::Time::from_ns(self.t_ns),
            level,
            message: message.to_owned(),
            name: process.to_owned(),
            file: String::new(),
            line: 0,
        };
        self.record_local(LOG, self.t_ns, &log)
    }

    fn record(
        &mut self,
        channel: &'static schemas::topics::ChannelInfo,
        sent: &Sent,
    ) -> Result<()> {
        let msg = RecordedMessage::from_sent(channel, sent)?;
        if let Some(seg) = self.segments.as_mut() {
            if seg.full(msg.json.len(), msg.header.log_time_ns) {
                self.sink.finish()?;
                let next = seg.index + 1;
                self.sink = seg.open(next)?;
            }
            seg.bytes += msg.json.len() as u64;
            seg.start_ns.get_or_insert(msg.header.log_time_ns);
        }
        self.sink.message(msg)?;
        *self.counts.entry(channel.topic).or_default() += 1;
        // a message lost on the bus shows as a jump in the sequence: say so
        // at once, in the recording too, and fail the run at its end
        let next = self.next_sequence.entry(channel.topic).or_insert(0);
        let seq = sent.header.sequence;
        let expected = *next;
        *next = seq + 1;
        if seq != expected {
            let why = if seq > expected {
                format!(
                    "{}: {} message(s) lost on the bus before sequence {seq}",
                    channel.topic,
                    seq - expected
                )
            } else {
                format!(
                    "{}: sequence {seq} arrived after {} (repeated or reordered)",
                    channel.topic,
                    expected - 1
                )
            };
            eprintln!("coupler: {why}");
            self.gaps.push(why.clone());
            self.log("coupler", schemas::foxglove::ERROR, &why)?;
        }
        self.t_ns = self.t_ns.max(sent.header.log_time_ns);
        // every lifecycle event but a heartbeat is a log line too
        if channel.topic.ends_with("/lifecycle")
            && let Ok(l) = decode::<Lifecycle>(channel.topic, &sent.postcard)
            && l.event != LifecycleEvent::Heartbeat
        {
            let level = match l.event {
                LifecycleEvent::Failed | LifecycleEvent::PeerLost => schemas::foxglove::ERROR,
                _ => schemas::foxglove::INFO,
            };
            let text = if l.reason.is_empty() {
                format!("{:?}", l.event)
            } else {
                format!("{:?}: {}", l.event, l.reason)
            };
            self.log(&l.process, level, &text)?;
        }
        Ok(())
    }

    fn publish<M: Message>(
        &mut self,
        publisher: &mut Publisher<M>,
        log_time_ns: u64,
        msg: &M,
    ) -> Result<()> {
        let sent = publisher.send(log_time_ns, msg)?;
        let channel = schemas::topics::channel(publisher.topic()).expect("known topic");
        self.record(channel, &sent)
    }
}

/// State of the run as the coupler sees it.
#[derive(Default)]
struct RunState {
    run: Option<RunDescription>,
    micro_counts_by_window: BTreeMap<u32, Vec<ClassCount>>,
    windows_seen: u32,
    psd_seen: u32,
    micro_finished: Option<Lifecycle>,
    macro_finished: Option<Lifecycle>,
    failure: Option<String>,
    versions: BTreeMap<String, String>,
    sim_time_s: f64,
    /// One-way bus latency of each statistics window (publish → receive), ns.
    stats_latency_ns: Vec<u64>,
    /// Kernel updates made but not yet sent (flow control, see
    /// [`KERNEL_IN_FLIGHT`]), with their log times.
    pending_kernel: std::collections::VecDeque<(u64, schemas::messages::KernelUpdate)>,
    kernel_sent: u32,
    /// Statistics windows recorded but not yet fitted.
    pending_stats: std::collections::VecDeque<Sent>,
    /// Since when an exited peer's messages have been seen missing.
    short_since: Option<Instant>,
    /// The checkpoint boundary (windows done) waiting for its last PSD
    /// snapshot; no further window is fitted meanwhile.
    ckpt_wait: Option<u32>,
    /// What each peer's `started` must say: "" for a fresh run, "resumed
    /// from checkpoint wNNNNNN" for a resumed one.
    expect_started: String,
    /// The last window's estimates, η and K0 with their intervals.
    last_estimates: Option<String>,
}

/// What the coupler's checkpoint holds: the estimators and the run's
/// counters at a boundary (where every window before it has been fitted,
/// sent and answered, and nothing after it has been fitted).
#[derive(Clone, serde::Serialize, serde::Deserialize)]
pub struct CouplerState {
    feeder: Feeder,
    run: Option<RunDescription>,
    micro_counts_by_window: BTreeMap<u32, Vec<ClassCount>>,
    windows_seen: u32,
    psd_seen: u32,
    kernel_sent: u32,
    sim_time_s: f64,
    versions: BTreeMap<String, String>,
    recorder_t_ns: u64,
    acks_t_ns: u64,
}

impl CouplerState {
    fn of(state: &RunState, feeder: &Feeder, rec: &Recorder, acks: &Acks) -> Self {
        CouplerState {
            feeder: feeder.clone(),
            run: state.run.clone(),
            micro_counts_by_window: state.micro_counts_by_window.clone(),
            windows_seen: state.windows_seen,
            psd_seen: state.psd_seen,
            kernel_sent: state.kernel_sent,
            sim_time_s: state.sim_time_s,
            versions: state.versions.clone(),
            recorder_t_ns: rec.t_ns,
            acks_t_ns: acks.t_ns,
        }
    }

    /// Puts the checkpoint's state back.
    fn restore(
        self,
        state: &mut RunState,
        feeder: &mut Feeder,
        rec: &mut Recorder,
        acks: &mut Acks,
    ) {
        *feeder = self.feeder;
        state.run = self.run;
        state.micro_counts_by_window = self.micro_counts_by_window;
        state.windows_seen = self.windows_seen;
        state.psd_seen = self.psd_seen;
        state.kernel_sent = self.kernel_sent;
        state.sim_time_s = self.sim_time_s;
        state.versions.extend(self.versions);
        rec.t_ns = self.recorder_t_ns;
        acks.t_ns = self.acks_t_ns;
    }
}

/// Writes the coupler's checkpoint of boundary `windows_done`, once
/// everything recorded so far is in the file.
fn write_checkpoint(
    ck: &Checkpointer<CouplerState>,
    windows_done: u32,
    state: &RunState,
    feeder: &Feeder,
    rec: &mut Recorder,
    acks: &Acks,
) -> Result<()> {
    rec.sink.flush()?;
    let published = CHANNELS
        .iter()
        .filter(|c| c.publisher == Process::Coupler)
        .map(|c| TopicCount {
            topic: c.topic.into(),
            count: rec.counts.get(c.topic).copied().unwrap_or(0),
        })
        .collect();
    let s = CouplerState::of(state, feeder, rec, acks);
    if ck.write(windows_done, state.sim_time_s, published, &s)
        && let Some(dir) = ck.dir()
    {
        schemas::checkpoint::prune(dir);
    }
    Ok(())
}

/// How long an exited peer's missing messages must stay missing before
/// the run fails for them (they could still be in a buffer being drained).
const SHORT_CONFIRM: Duration = Duration::from_millis(200);

/// The messages a finished peer that has exited said it published but
/// that never arrived, as a sentence, or `None`.
fn missing_from_exited(state: &RunState, exited: &[Process], rec: &Recorder) -> Option<String> {
    for (process, last) in [
        (Process::Micro, &state.micro_finished),
        (Process::Macro, &state.macro_finished),
    ] {
        let Some(last) = last.as_ref().filter(|_| exited.contains(&process)) else {
            continue;
        };
        let short: Vec<String> = last
            .published
            .iter()
            .filter_map(|c| {
                // the last message counted those before it
                let want = c.count + u64::from(c.topic.ends_with("/lifecycle"));
                let got = rec.counts.get(c.topic.as_str()).copied().unwrap_or(0);
                (got < want).then(|| format!("{} of {want} on {}", want - got, c.topic))
            })
            .collect();
        if !short.is_empty() {
            return Some(format!(
                "{} exited, but {} never arrived (it was not acknowledged: was the coupler stopped or frozen?); the recording holds what did",
                process.name(),
                short.join(", ")
            ));
        }
    }
    None
}

/// Kernel updates sent ahead of the PSD snapshots that answer them. The
/// coupler sends an update only while fewer than this are unanswered, so
/// that macro-pbe's kernel buffer and the coupler's PSD buffer (each
/// [`schemas::bus::SUBSCRIBER_BUFFER`]) never fill: a full one would block
/// the coupler's send while macro-pbe blocks on its PSD send, a deadlock
/// that a fast micro side with more than 256 windows used to reach.
const KERNEL_IN_FLIGHT: u32 = (schemas::bus::SUBSCRIBER_BUFFER / 2) as u32;

/// Sends the pending kernel updates that flow control allows.
fn send_kernel_updates(
    state: &mut RunState,
    kernel_pub: &mut Publisher<schemas::messages::KernelUpdate>,
    rec: &mut Recorder,
) -> Result<bool> {
    let mut sent = false;
    while state.kernel_sent < state.psd_seen + KERNEL_IN_FLIGHT
        && let Some((log_time_ns, update)) = state.pending_kernel.pop_front()
    {
        rec.publish(kernel_pub, log_time_ns, &update)?;
        state.kernel_sent += 1;
        sent = true;
    }
    Ok(sent)
}

/// User plus system CPU time of this process or of its reaped children, s.
fn cpu_s(who: libc::c_int) -> f64 {
    // SAFETY: getrusage(2) fills the struct it is given; all-zero is a valid rusage.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(who, &mut u) } != 0 {
        return f64::NAN;
    }
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(u.ru_utime) + t(u.ru_stime)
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

pub fn live(args: LiveArgs, stop: Arc<AtomicBool>) -> Result<ExitCode> {
    let wall = Instant::now();
    // the run id first (a second run with it fails here), then the folder:
    // nothing is written before both are known good
    let bus = Bus::new(Process::Coupler, &args.run_id, stop.clone())?;
    let (out, resume) = match &args.resume {
        Some(dir) => {
            let out = crate::out_dir::OutDir::existing(dir)?;
            let r = crate::resume::prepare(&out.path, &args.scene.text)?;
            (out, Some(r))
        }
        None => (
            crate::out_dir::OutDir::prepare(
                args.out_dir.as_deref(),
                args.force,
                &args.scene.scene.scene.name,
            )?,
            None,
        ),
    };
    let segment = resume.as_ref().map_or(0, |r| r.segment);
    let mcap_path = schemas::recording::segment_path(&out.path, segment);
    // the children read the same scene text, so write it where they can
    let scene_path = out.path.join("scene.toml");
    if resume.is_none() {
        std::fs::write(&scene_path, &args.scene.text)
            .with_context(|| format!("writing {}", scene_path.display()))?;
    }
    if let Some(r) = &resume
        && !args.quiet
    {
        eprintln!(
            "coupler: resuming {} from checkpoint {} (t = {} s, {} windows done); recording into {}",
            out.path.display(),
            r.name,
            r.coupler.t_s,
            r.coupler.windows_done,
            mcap_path.display()
        );
    }

    let scene = &args.scene.scene;
    let mut run_meta = BTreeMap::new();
    run_meta.insert("run_id".into(), args.run_id.clone());
    run_meta.insert("scene_name".into(), scene.scene.name.clone());
    run_meta.insert("scene_file".into(), args.scene.display_name());
    run_meta.insert("scene".into(), args.scene.text.clone());
    run_meta.insert("seed".into(), scene.scene.seed.to_string());
    run_meta.insert("coupler_version".into(), schemas::VERSION.into());
    if let Some(r) = &resume {
        run_meta.insert("resumed_from".into(), r.name.clone());
    }
    let mut segments = Segments {
        split: args.split,
        dir: out.path.clone(),
        index: segment,
        run_meta,
        scene_text: args.scene.text.clone(),
        bytes: 0,
        start_ns: None,
    };
    let mut rec = Recorder::new(segments.open(segment)?);
    if args.split.max_bytes.is_some() || args.split.max_duration_ns.is_some() {
        rec.segments = Some(segments);
    }

    let checkpoints = (args.scene.scene.time.checkpoint_every_s > 0.0 || resume.is_some())
        .then(|| out.path.join(schemas::checkpoint::DIR_NAME));
    let result = run_loop(
        &args,
        &bus,
        &scene_path,
        &mut rec,
        &stop,
        checkpoints,
        resume,
    );

    let (code, state) = match result {
        Ok((code, state)) => (Ok(code), Some(state)),
        Err(e) => (schemas::signals::unless_interrupted(Err(e), &stop), None),
    };
    let mut summary = BTreeMap::new();
    summary.insert(
        "wall_s".into(),
        format!("{:.3}", wall.elapsed().as_secs_f64()),
    );
    for (topic, n) in &rec.counts {
        summary.insert(format!("recorded{topic}"), n.to_string());
    }
    if let Some(mut s) = state {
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
        let (own_cpu, children_cpu) = (cpu_s(libc::RUSAGE_SELF), cpu_s(libc::RUSAGE_CHILDREN));
        summary.insert("coupler_cpu_s".into(), format!("{own_cpu:.3}"));
        summary.insert("children_cpu_s".into(), format!("{children_cpu:.3}"));
        if !args.quiet {
            eprintln!(
                "coupler: {} windows to t = {} s in {:.3} s wall; statistics-window latency p50 {:.1} µs, p99 {:.1} µs",
                s.windows_seen,
                s.sim_time_s,
                wall.elapsed().as_secs_f64(),
                p50 as f64 / 1e3,
                p99 as f64 / 1e3
            );
            eprintln!(
                "coupler: CPU time: coupler {own_cpu:.2} s, micro-dpm and macro-pbe {children_cpu:.2} s"
            );
            if let Some(e) = &s.last_estimates {
                eprintln!("coupler: at the end: {e}");
            }
            let dir = out.path.display();
            eprintln!(
                "coupler: next: `coupler report {dir}` (figures into {dir}/report), or open the recording in Foxglove with docs/foxglove/layout.json"
            );
        }
    }
    rec.sink.metadata("summary", summary)?;
    rec.sink.finish()?;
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

fn run_loop(
    args: &LiveArgs,
    bus: &Bus,
    scene_path: &Path,
    rec: &mut Recorder,
    stop: &Arc<AtomicBool>,
    checkpoints: Option<PathBuf>,
    resume: Option<crate::resume::Resume>,
) -> Result<(ExitCode, RunState)> {
    let scene = &args.scene.scene;
    let ck: Checkpointer<CouplerState> = Checkpointer::open(
        Process::Coupler,
        checkpoints.clone(),
        None,
        &args.scene.text,
    )?;
    // the peers write their checkpoints beside the coupler's, and resume
    // from the same boundary
    let mut checkpoint_args: Vec<std::ffi::OsString> = Vec::new();
    if let Some(dir) = &checkpoints {
        checkpoint_args.extend(["--checkpoints".into(), dir.clone().into_os_string()]);
    }
    if let Some(r) = &resume {
        checkpoint_args.extend(["--resume".into(), r.boundary.clone().into_os_string()]);
    }
    let subs: Vec<RawSubscriber> = CHANNELS
        .iter()
        .filter(|c| c.publisher != Process::Coupler)
        .map(|c| bus.raw_subscriber(c))
        .collect::<Result<_, _>>()?;
    let mut life = LifecyclePublisher::new(bus, schemas::VERSION)?;
    let mut kernel_pub = bus.publisher(KERNEL)?;
    let mut comparison_pub = bus.publisher(COMPARISON)?;

    let mut peers = Vec::new();
    if !args.attach {
        for p in [Process::Macro, Process::Micro] {
            peers.push(spawn(
                p,
                &args.scene,
                &args.run_id,
                scene_path,
                &checkpoint_args,
            )?);
        }
    } else if !args.quiet {
        let extra: Vec<String> = checkpoint_args
            .iter()
            .map(|a| a.to_string_lossy().into_owned())
            .collect();
        eprintln!(
            "coupler: waiting for micro-dpm and macro-pbe, each started as `<it> run {} --run-id {} {}` (see README: three terminals)",
            scene_path.display(),
            args.run_id,
            extra.join(" ")
        );
    }
    let mut acks = Acks::default();
    // a peer that exits before subscribing (bad scene, no room for its
    // particles) ends the wait at once
    let scene_name = args.scene.display_name();
    let mut exited = || {
        peers.iter_mut().find_map(|p| match p.child.try_wait() {
            Ok(Some(status)) => Some(format!(
                "{} exited ({status}) before the run began with scene {scene_name}; its message is above",
                p.process.name()
            )),
            _ => None,
        })
    };
    let connect = life
        .publisher()
        .wait_for_subscribers_unless(stop, &mut exited)
        .and_then(|()| kernel_pub.wait_for_subscribers_unless(stop, &mut exited));
    if let Err(e) = connect {
        // stopped (or a peer missing) before the run began: whatever the
        // peers already published still goes into the recording
        interrupt(&mut peers);
        let deadline = Instant::now() + SHUTDOWN_GRACE;
        loop {
            let worked = drain_into(&subs, rec, &mut acks, &mut life)? > 0;
            let peers_done = peers
                .iter_mut()
                .all(|p| matches!(p.child.try_wait(), Ok(Some(_))));
            if (peers_done && !worked) || Instant::now() > deadline {
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        reap(&mut peers);
        drain_into(&subs, rec, &mut acks, &mut life)?;
        return Err(e.into());
    }
    let mut feeder = Feeder::with_options(
        scene.v0_m3(),
        scene.time.aggregation_from_s,
        scene.coupler.k0_feed,
        scene.coupler.eta_sliding_s,
        scene.coupler.rate_fit_choice,
    );
    let mut state = RunState::default();
    state
        .versions
        .insert("coupler".into(), schemas::VERSION.into());
    // a resumed run: the estimators and counters of the checkpoint, every
    // channel's sequence going on from the cut
    let resumed = resume.is_some();
    if let Some(r) = resume {
        for (topic, &n) in &r.cut {
            if let Some(c) = schemas::topics::channel(topic) {
                rec.counts.insert(c.topic, n);
                rec.next_sequence.insert(c.topic, n);
            }
        }
        let at = |t: &str| r.cut.get(t).copied().unwrap_or(0);
        kernel_pub.resume_at(at(KERNEL.name));
        comparison_pub.resume_at(at(COMPARISON.name));
        life.resume_at(at(COUPLER_LIFECYCLE.name));
        state.expect_started = format!("resumed from checkpoint {}", r.name);
        r.coupler
            .state
            .restore(&mut state, &mut feeder, rec, &mut acks);
    }
    let sent = life.send(
        LifecycleEvent::Started,
        state.sim_time_s,
        &state.expect_started,
        vec![],
    )?;
    rec.record(COUPLER_LIFECYCLE.channel(), &sent)?;
    // the boundary before the first window: written once the run's
    // description is in (the micro side's warm-up checkpoints need it)
    let mut first_boundary_written =
        resumed || !ck.enabled() || scene.warm_up_checkpoints_s().is_empty();
    let progress = progress_bar(args.quiet, scene.time.end_s);
    let windows = scene.windows();
    let mut coupler_finished = false;
    let mut interrupted_at: Option<Instant> = None;
    let mut last_check = Instant::now();
    let mut lost_peer: Option<Process> = None;
    // asked to stop (Failed published): peers get a moment to stop on their own
    let mut failed_at: Option<Instant> = None;

    let mut last_work = Instant::now();
    loop {
        let mut worked = false;
        // once stopping, record but feed no more
        let feeding =
            interrupted_at.is_none() && failed_at.is_none() && !stop.load(Ordering::Relaxed);
        let mut out = Outputs {
            feeder: &mut feeder,
            kernel_pub: &mut kernel_pub,
            comparison_pub: &mut comparison_pub,
            rec,
        };
        for sub in &subs {
            while let Some(sent) = sub.try_recv()? {
                worked = true;
                if sub.channel().topic == STATS.name {
                    let now = schemas::wall_clock_ns();
                    state
                        .stats_latency_ns
                        .push(now.saturating_sub(sent.header.publish_time_ns));
                }
                out.rec.record(sub.channel(), &sent)?;
                acks.note(sub.channel().topic, &sent);
                if sub.channel().topic == STATS.name {
                    // fitted below, one per pass: recording and acks never
                    // wait behind the estimators
                    state.pending_stats.push_back(sent);
                    continue;
                }
                let topic = sub.channel().topic;
                handle(topic, &sent, &mut state, &mut out, scene.v0_m3(), feeding)?;
            }
        }
        if !first_boundary_written && state.run.is_some() && state.windows_seen == 0 {
            write_checkpoint(&ck, 0, &state, out.feeder, out.rec, &acks)?;
            first_boundary_written = true;
        }
        // at a checkpoint boundary the next window waits for the last
        // snapshot before it (see `ckpt_wait`)
        if !feeding {
            state.ckpt_wait = None;
        }
        if state.ckpt_wait.is_none()
            && let Some(sent) = state.pending_stats.pop_front()
        {
            worked = true;
            handle(
                STATS.name,
                &sent,
                &mut state,
                &mut out,
                scene.v0_m3(),
                feeding,
            )?;
            let k = state.windows_seen.saturating_sub(1);
            if feeding && ck.enabled() && scene.checkpoint_after_window(k) {
                state.ckpt_wait = Some(k + 1);
            }
        }
        if interrupted_at.is_none() && failed_at.is_none() {
            worked |= send_kernel_updates(&mut state, &mut kernel_pub, rec)?;
        }
        if let Some(n) = state.ckpt_wait
            && state.psd_seen >= n
        {
            write_checkpoint(&ck, n, &state, &feeder, rec, &acks)?;
            state.ckpt_wait = None;
        }
        acks.attach(&subs, &mut life, rec)?;
        acks.send(&mut life, rec)?;
        progress.set_position((state.sim_time_s * 1000.0) as u64);

        if state.failure.is_none()
            && !coupler_finished
            && let Some((dead, how)) = bus.lost_peer_every(&expected_peers(&state), &mut last_check)
        {
            // (a merely absent node counts only at its second sighting, see lost_peer_every)
            let how = format!("(its iceoryx2 node is {how}: killed?)");
            let why = peer_lost(
                dead,
                &how,
                &state,
                &mut life,
                rec,
                &kernel_pub,
                &comparison_pub,
            )?;
            state.failure = Some(why);
        }
        if state.failure.is_some()
            && failed_at.is_none()
            && interrupted_at.is_none()
            && !stop.load(Ordering::Relaxed)
        {
            failed_at = Some(Instant::now());
            let why = state.failure.clone().unwrap_or_default();
            let sent = life.send(
                LifecycleEvent::Failed,
                state.sim_time_s,
                &why,
                published(&kernel_pub, &comparison_pub),
            )?;
            rec.record(COUPLER_LIFECYCLE.channel(), &sent)?;
        }
        // peers told of the failure stop by themselves; those that do not
        // within half a second are interrupted
        if let Some(at) = failed_at
            && interrupted_at.is_none()
        {
            let peers_done = peers
                .iter_mut()
                .all(|p| matches!(p.child.try_wait(), Ok(Some(_))));
            if peers_done || at.elapsed() > Duration::from_millis(500) {
                interrupted_at = Some(Instant::now());
                interrupt(&mut peers);
            }
        }
        if stop.load(Ordering::Relaxed) && interrupted_at.is_none() {
            interrupted_at = Some(Instant::now());
            let sent = life.send(
                LifecycleEvent::Failed,
                state.sim_time_s,
                "interrupted (Ctrl-C)",
                published(&kernel_pub, &comparison_pub),
            )?;
            rec.record(COUPLER_LIFECYCLE.channel(), &sent)?;
            interrupt(&mut peers);
        }
        if let Some(at) = interrupted_at {
            let peers_done = peers
                .iter_mut()
                .all(|p| matches!(p.child.try_wait(), Ok(Some(_))));
            if (peers_done && !worked) || at.elapsed() > SHUTDOWN_GRACE {
                // what the peers sent between this pass's drain and their exit
                drain_into(&subs, rec, &mut acks, &mut life)?;
                break;
            }
        }
        // normal end: both peers finished (and were acknowledged), every
        // window was answered and compared; the coupler's word is the last
        if interrupted_at.is_none()
            && !coupler_finished
            && state.micro_finished.is_some()
            && state.macro_finished.is_some()
            && state.windows_seen == windows
            && state.psd_seen == windows
        {
            let sent = life.send(
                LifecycleEvent::Finished,
                state.sim_time_s,
                "",
                published(&kernel_pub, &comparison_pub),
            )?;
            rec.record(COUPLER_LIFECYCLE.channel(), &sent)?;
            coupler_finished = true;
        }
        if coupler_finished {
            break;
        }
        // a peer that said its last word and then exited: everything it
        // said it published must have arrived (a peer whose last messages
        // were never acknowledged, e.g. while the coupler was stopped,
        // takes unread samples with it)
        if interrupted_at.is_none() && failed_at.is_none() && state.failure.is_none() {
            let exited: Vec<Process> = peers
                .iter_mut()
                .filter_map(|p| matches!(p.child.try_wait(), Ok(Some(_))).then_some(p.process))
                .chain(
                    args.attach
                        .then_some([Process::Micro, Process::Macro])
                        .into_iter()
                        .flatten()
                        .filter(|&p| bus.peer_gone(p).is_some()),
                )
                .collect();
            match missing_from_exited(&state, &exited, rec) {
                Some(why)
                    if state
                        .short_since
                        .is_some_and(|t| t.elapsed() > SHORT_CONFIRM) =>
                {
                    let sent = life.send(LifecycleEvent::Failed, state.sim_time_s, &why, vec![])?;
                    rec.record(COUPLER_LIFECYCLE.channel(), &sent)?;
                    state.failure = Some(why);
                }
                Some(_) => {
                    state.short_since.get_or_insert_with(Instant::now);
                }
                None => state.short_since = None,
            }
        }
        if interrupted_at.is_none() && failed_at.is_none() && state.failure.is_none() {
            let mut lost = None;
            for p in peers.iter_mut() {
                if let Ok(Some(status)) = p.child.try_wait()
                    && !status.success()
                {
                    lost = Some(format!("({status})"));
                    lost_peer = Some(p.process);
                    break;
                }
            }
            if let (Some(how), Some(who)) = (lost, lost_peer) {
                let why = peer_lost(
                    who,
                    &how,
                    &state,
                    &mut life,
                    rec,
                    &kernel_pub,
                    &comparison_pub,
                )?;
                state.failure = Some(why);
            }
        }
        // polls every 100 µs while messages come (the exchanges of a fast
        // scene are lock-step), every 2 ms once nothing has come for 20 ms
        // (a bed sends a window a minute; polling at 100 µs throughout
        // cost a tenth of a core)
        if worked {
            last_work = Instant::now();
        } else if last_work.elapsed() < IDLE_AFTER {
            std::thread::sleep(POLL_BUSY);
        } else {
            std::thread::sleep(POLL_IDLE);
        }
    }
    progress.finish_and_clear();
    reap(&mut peers);
    if stop.load(Ordering::Relaxed) {
        if !args.quiet {
            eprintln!("coupler: interrupted at t = {:.3} s", state.sim_time_s);
        }
        return Ok((ExitCode::from(130), state));
    }
    if let Some(why) = &state.failure {
        return Err(anyhow!("the run failed: {why}"));
    }
    if !rec.gaps.is_empty() {
        return Err(anyhow!(
            "the recording has gaps (every message is kept, but some never arrived): {}",
            rec.gaps.join("; ")
        ));
    }
    Ok((ExitCode::SUCCESS, state))
}

/// The coupler's poll interval while messages come, and once none has
/// come for [`IDLE_AFTER`].
const POLL_BUSY: Duration = Duration::from_micros(100);
const POLL_IDLE: Duration = Duration::from_millis(2);
const IDLE_AFTER: Duration = Duration::from_millis(20);

/// The coupler's receipts of its peers' last words (see
/// [`schemas::lifecycle::await_ack`]).
#[derive(Default)]
struct Acks {
    /// Peers that sent `finished` or `failed`.
    finals: BTreeMap<String, Process>,
    /// What was last acknowledged to each.
    acked: BTreeMap<String, Vec<TopicCount>>,
    /// Latest sim time seen, ns: acks are stamped with it (log_time never goes back).
    t_ns: u64,
    /// Peers that said `started` and have not been told `attached` yet.
    starting: BTreeMap<String, Process>,
}

impl Acks {
    /// Notes a peer's lifecycle message if it is a last word.
    fn note(&mut self, topic: &str, sent: &Sent) {
        self.t_ns = self.t_ns.max(sent.header.log_time_ns);
        let Some(p) = Process::ALL
            .into_iter()
            .find(|p| schemas::topics::lifecycle_topic(*p).name == topic)
        else {
            return;
        };
        if let Ok(l) = decode::<Lifecycle>(topic, &sent.postcard) {
            match l.event {
                LifecycleEvent::Finished | LifecycleEvent::Failed => {
                    self.finals.insert(l.process, p);
                }
                LifecycleEvent::Started => {
                    self.starting.insert(l.process, p);
                }
                _ => {}
            }
        }
    }

    /// Answers each peer's `started` with `attached` once every subscriber
    /// has connected to the channels that now exist: a peer creates all its
    /// publishers before it says `started`, so after this nothing it sends
    /// can meet an unconnected subscriber (see `RawSubscriber::connect`).
    fn attach(
        &mut self,
        subs: &[RawSubscriber],
        life: &mut LifecyclePublisher,
        rec: &mut Recorder,
    ) -> Result<()> {
        if self.starting.is_empty() {
            return Ok(());
        }
        for sub in subs {
            sub.connect()?;
        }
        for name in std::mem::take(&mut self.starting).into_keys() {
            // the peer may be gone already: a failed answer is no error
            if let Ok(sent) = life.send(
                LifecycleEvent::Attached,
                self.t_ns as f64 * 1e-9,
                &name,
                vec![],
            ) {
                rec.record(COUPLER_LIFECYCLE.channel(), &sent)?;
            }
        }
        Ok(())
    }

    /// Acknowledges, to each peer that has said its last word, what has been
    /// recorded of it, when that changed.
    fn send(&mut self, life: &mut LifecyclePublisher, rec: &mut Recorder) -> Result<()> {
        for (name, &p) in &self.finals {
            let counts: Vec<TopicCount> = schemas::topics::published_by(p)
                .map(|c| TopicCount {
                    topic: c.topic.into(),
                    count: rec.counts.get(c.topic).copied().unwrap_or(0),
                })
                .collect();
            if self.acked.get(name) != Some(&counts) {
                // the peer may be gone already: a failed ack is no error
                if let Ok(sent) = life.send(
                    LifecycleEvent::Ack,
                    self.t_ns as f64 * 1e-9,
                    name,
                    counts.clone(),
                ) {
                    rec.record(COUPLER_LIFECYCLE.channel(), &sent)?;
                }
                self.acked.insert(name.clone(), counts);
            }
        }
        Ok(())
    }
}

/// Records everything waiting on `subs` and acknowledges last words;
/// returns how many messages there were.
fn drain_into(
    subs: &[RawSubscriber],
    rec: &mut Recorder,
    acks: &mut Acks,
    life: &mut LifecyclePublisher,
) -> Result<usize> {
    let mut n = 0;
    for sub in subs {
        while let Some(sent) = sub.try_recv()? {
            rec.record(sub.channel(), &sent)?;
            acks.note(sub.channel().topic, &sent);
            n += 1;
        }
    }
    acks.attach(subs, life, rec)?;
    acks.send(life, rec)?;
    Ok(n)
}

/// The peers that should still be on the bus: those that have not said
/// they finished.
fn expected_peers(state: &RunState) -> Vec<Process> {
    let mut p = Vec::new();
    if state.micro_finished.is_none() {
        p.push(Process::Micro);
    }
    if state.macro_finished.is_none() {
        p.push(Process::Macro);
    }
    p
}

/// Records who died and when; returns the reason.
fn peer_lost(
    who: Process,
    how: &str,
    state: &RunState,
    life: &mut LifecyclePublisher,
    rec: &mut Recorder,
    kernel_pub: &Publisher<schemas::messages::KernelUpdate>,
    comparison_pub: &Publisher<schemas::messages::Comparison>,
) -> Result<String> {
    let why = format!(
        "{} died {how} at sim time {} s, wall clock {} ns",
        who.name(),
        state.sim_time_s,
        schemas::wall_clock_ns()
    );
    let sent = life.send(
        LifecycleEvent::PeerLost,
        state.sim_time_s,
        &why,
        published(kernel_pub, comparison_pub),
    )?;
    rec.record(COUPLER_LIFECYCLE.channel(), &sent)?;
    Ok(why)
}

fn published<A: Message, B: Message>(a: &Publisher<A>, b: &Publisher<B>) -> Vec<TopicCount> {
    vec![
        TopicCount {
            topic: a.topic().into(),
            count: a.published(),
        },
        TopicCount {
            topic: b.topic().into(),
            count: b.published(),
        },
    ]
}

fn reap(peers: &mut [Peer]) {
    let deadline = Instant::now() + SHUTDOWN_GRACE;
    for p in peers.iter_mut() {
        loop {
            match p.child.try_wait() {
                Ok(Some(_)) | Err(_) => break,
                Ok(None) if Instant::now() > deadline => {
                    let _ = p.child.kill();
                    let _ = p.child.wait();
                    break;
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(5)),
            }
        }
    }
}

/// The run's progress line: it fits 80 columns (see the test).
const PROGRESS: &str =
    "{bar:20} sim {pos}/{len} ms, {elapsed_precise} elapsed, ~{eta_precise} left";

fn progress_bar(quiet: bool, end_s: f64) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(
        Some((end_s * 1000.0) as u64),
        if quiet {
            ProgressDrawTarget::hidden()
        } else {
            ProgressDrawTarget::stderr()
        },
    );
    bar.set_style(
        ProgressStyle::with_template(PROGRESS).unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}

/// What handling a message may write to: the estimators, the coupler's
/// publishers and the recording.
struct Outputs<'a> {
    feeder: &'a mut Feeder,
    kernel_pub: &'a mut Publisher<schemas::messages::KernelUpdate>,
    comparison_pub: &'a mut Publisher<schemas::messages::Comparison>,
    rec: &'a mut Recorder,
}

fn handle(
    topic: &str,
    sent: &Sent,
    state: &mut RunState,
    out: &mut Outputs,
    v0_m3: f64,
    feeding: bool,
) -> Result<()> {
    let Outputs {
        feeder,
        kernel_pub,
        comparison_pub,
        rec,
    } = out;
    if topic == RUN.name {
        state.run = Some(decode(topic, &sent.postcard)?);
    } else if topic == STATS.name {
        let w: schemas::messages::StatsWindow = decode(topic, &sent.postcard)?;
        rec.record_local(
            COLLISION_GRID,
            sent.header.log_time_ns,
            &schemas::foxglove::collision_grid(&w, sent.header.log_time_ns),
        )?;
        let (update, _) = feeder.window(&w);
        state.last_estimates = Some(format!(
            "η = {:.4} 1/s (95 % [{:.4}, {:.4}]; least squares {:.4}), K0 = {:.4e} (95 % [{:.4e}, {:.4e}]) over {} collisions and {} aggregations",
            update.eta_per_s,
            update.eta_ci95.lo,
            update.eta_ci95.hi,
            update.eta_ls_per_s,
            update.k0.at(update.t1_s),
            update.k0_ci95.lo,
            update.k0_ci95.hi,
            update.collisions,
            update.aggregations
        ));
        if feeding {
            state
                .pending_kernel
                .push_back((sent.header.log_time_ns, update));
            send_kernel_updates(state, kernel_pub, rec)?;
        }
        state
            .micro_counts_by_window
            .insert(w.window, w.counts_t1.clone());
        state.windows_seen += 1;
        state.sim_time_s = w.t1_s;
    } else if topic == PSD.name {
        let snap: schemas::messages::PsdSnapshot = decode(topic, &sent.postcard)?;
        if let Some(micro) = state.micro_counts_by_window.remove(&snap.window)
            && feeding
        {
            let c = compare(&snap, &micro, v0_m3);
            rec.publish(comparison_pub, sent.header.log_time_ns, &c)?;
        }
        state.psd_seen += 1;
    } else if topic == MICRO_LIFECYCLE.name || topic == MACRO_LIFECYCLE.name {
        let l: Lifecycle = decode(topic, &sent.postcard)?;
        state.versions.insert(l.process.clone(), l.version.clone());
        match l.event {
            LifecycleEvent::Finished if topic == MICRO_LIFECYCLE.name => {
                state.micro_finished = Some(l)
            }
            LifecycleEvent::Finished => state.macro_finished = Some(l),
            LifecycleEvent::Failed if state.failure.is_none() => {
                state.failure = Some(format!("{} failed: {}", l.process, l.reason));
            }
            LifecycleEvent::Started
                if l.reason != state.expect_started && state.failure.is_none() =>
            {
                let said = if l.reason.is_empty() {
                    "started afresh".to_owned()
                } else {
                    l.reason.clone()
                };
                let want = if state.expect_started.is_empty() {
                    "a fresh run (start it without --resume)".to_owned()
                } else {
                    format!(
                        "{} (start it with --resume on that boundary)",
                        state.expect_started
                    )
                };
                state.failure = Some(format!("{} {said}, but this run is {want}", l.process));
            }
            // the micro side's sim time within a long window, for the bar
            LifecycleEvent::Heartbeat if topic == MICRO_LIFECYCLE.name => {
                state.sim_time_s = state.sim_time_s.max(l.sim_time_s);
            }
            _ => {}
        }
    }
    Ok(())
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
            .replace("{eta_precise}", "99:59:59");
        assert!(line.chars().count() <= 80, "{line}");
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
        assert_eq!(rec.counts.get(LOG.name), Some(&1));
    }
}
