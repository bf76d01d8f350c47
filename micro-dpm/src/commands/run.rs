//! `micro-dpm run`: simulate the scene and publish its windows on the bus.

use std::cell::RefCell;
use std::path::PathBuf;
use std::process::ExitCode;
use std::rc::Rc;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use schemas::bus::Bus;
use schemas::checkpoint::Checkpointer;
use schemas::lifecycle::LifecyclePublisher;
use schemas::messages::{LifecycleEvent, RunDescription, TopicCount};
use schemas::scene::SceneSource;
use schemas::topics::{COUPLER_LIFECYCLE, GAS, PARTICLES, Process, RUN, STATS};

use micro_dpm::Micro;
use micro_dpm::bed::BedError;

#[derive(Parser)]
#[command(
    name = "micro-dpm",
    version = schemas::VERSION,
    about = "Micro side: simulates particles and publishes collision statistics"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scene and publish its statistics windows on the bus of RUN_ID.
    Run {
        /// Scene file (TOML); the embedded quickstart when omitted.
        scene: Option<PathBuf>,
        /// Run id shared by the three processes of one run.
        #[arg(long)]
        run_id: String,
        /// Write checkpoints into DIR (`time.checkpoint_every_s` apart).
        #[arg(long, value_name = "DIR")]
        checkpoints: Option<PathBuf>,
        /// Resume from a checkpoint: a boundary folder (`…/checkpoints/w000012`),
        /// or a checkpoints or run folder (its latest complete boundary).
        /// Checkpoints go on in the same folder.
        #[arg(long, value_name = "PATH")]
        resume: Option<PathBuf>,
    },
    /// Run a bed scene, aggregating as a live run does (from the first
    /// window at or after `time.aggregation_from_s`), and write a PNG
    /// picture of the bed at each given time: front view by class, solids
    /// fraction through the depth, legend, scale bar and time (needs the
    /// chart font, as `coupler report`).
    Snapshot {
        /// A bed scene file (TOML): pseudo-3D or 3D.
        scene: PathBuf,
        /// Times, s, comma separated (e.g. 0,3,6,9,12,15).
        #[arg(long, value_delimiter = ',', required = true)]
        at: Vec<f64>,
        /// Start from a checkpoint of this scene's bed instead of the
        /// packed start (as `bench --from`): a run folder, its checkpoints
        /// folder, a boundary, or a checkpoint file.
        #[arg(long, value_name = "CHECKPOINT")]
        from: Option<PathBuf>,
        /// Output folder of the PNG files.
        #[arg(long, default_value = "runs/snapshots")]
        out: PathBuf,
        /// Image resolution, pixels per millimetre (default: the bed at
        /// least 720 px tall, at least 4 px/mm).
        #[arg(long)]
        px_per_mm: Option<f64>,
    },
    /// Write the study's scene files (pseudo-3D and 3D beds, and their
    /// variants) into DIR; or, with --list, list the scenes of a folder.
    Scenes {
        /// Output folder of the scene files (e.g. `scenes`; needed unless
        /// --list: nothing is written unasked).
        #[arg(long, required_unless_present = "list")]
        out: Option<PathBuf>,
        /// List the scene files of DIR (default: scenes) instead, one line
        /// each: model, N0, classes, end, aggregation and the file's first
        /// comment line.
        #[arg(long, value_name = "DIR", num_args = 0..=1, default_missing_value = "scenes")]
        list: Option<PathBuf>,
    },
    /// The micro model against exact theory at any size: the shear box
    /// (Smoluchowski's shear kernel) or the granular gas (kinetic theory).
    Theory {
        #[command(subcommand)]
        check: crate::commands::theory::Check,
    },
    /// Simulate a bed scene without the bus and print speed figures.
    Bench {
        /// A bed scene file (TOML): pseudo-3D or 3D.
        scene: PathBuf,
        /// Run to this simulated time, s (the scene's end when omitted;
        /// `--sim-time` is an older name).
        #[arg(long, alias = "sim-time", conflicts_with = "duration")]
        end: Option<f64>,
        /// Run this many simulated seconds from the start (or from
        /// `--from`'s checkpoint), s.
        #[arg(long = "for", value_name = "SECONDS")]
        duration: Option<f64>,
        /// Start from a checkpoint of this scene's bed instead of the
        /// packed start: a run folder, its checkpoints folder, a boundary
        /// (`…/checkpoints/w000012`), or a checkpoint file (a boundary's
        /// micro.ckpt, a `coupler table` scene's `<scene>.ckpt`). Times a
        /// developed bed rather than the start-up burst.
        #[arg(long, value_name = "CHECKPOINT")]
        from: Option<PathBuf>,
        /// One JSON object instead of the table.
        #[arg(long)]
        json: bool,
    },
}

pub fn main() -> Result<ExitCode> {
    let cli = Cli::parse();
    if !matches!(cli.command, Command::Run { .. }) {
        schemas::signals::quiet_on_broken_pipe();
    }
    match cli.command {
        Command::Run {
            scene,
            run_id,
            checkpoints,
            resume,
        } => {
            let scene = SceneSource::load(scene.as_deref())?;
            let stop = schemas::signals::stop_flag().context("installing the Ctrl-C handler")?;
            let ckpt = Checkpointer::open(Process::Micro, checkpoints, resume, &scene.text)?;
            schemas::signals::unless_interrupted(run(&scene, &run_id, ckpt, stop.clone()), &stop)
        }
        Command::Snapshot {
            scene,
            from,
            at,
            out,
            px_per_mm,
        } => {
            for path in
                crate::commands::snapshot::snapshot(&scene, from.as_deref(), &at, &out, px_per_mm)?
            {
                println!("{}", path.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Scenes {
            list: Some(dir), ..
        } => {
            let bad = crate::commands::list_scenes::list(&dir)?;
            Ok(if bad == 0 {
                ExitCode::SUCCESS
            } else {
                eprintln!(
                    "micro-dpm: {bad} scene files in {} do not parse",
                    dir.display()
                );
                ExitCode::from(2)
            })
        }
        Command::Scenes {
            out: Some(out),
            list: None,
        } => {
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let files = micro_dpm::study_scenes::scene_files();
            for (name, text) in &files {
                let path = out.join(name);
                std::fs::write(&path, text)
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            println!("wrote {} scene files to {}", files.len(), out.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Scenes {
            out: None,
            list: None,
        } => anyhow::bail!(
            "scenes: give --out DIR to write the study's scene files (e.g. --out scenes), or --list [DIR] to list a folder's"
        ),
        Command::Bench {
            scene,
            end,
            duration,
            from,
            json,
        } => {
            let until = match (end, duration) {
                (Some(t), _) => crate::commands::bench::Until::End(t),
                (None, Some(d)) => crate::commands::bench::Until::For(d),
                (None, None) => crate::commands::bench::Until::SceneEnd,
            };
            crate::commands::bench::bench(&scene, from.as_deref(), until, json)
                .map(|()| ExitCode::SUCCESS)
        }
        Command::Theory { check } => {
            crate::commands::theory::theory(check).map(|()| ExitCode::SUCCESS)
        }
    }
}

fn run(
    source: &SceneSource,
    run_id: &str,
    mut ckpt: Checkpointer<Micro>,
    stop: Arc<AtomicBool>,
) -> Result<ExitCode> {
    let scene = &source.scene;
    // a resumed run starts from the checkpoint's micro model
    let (mut sim, resumed) = match ckpt.resumed.take() {
        Some(r) => (r.state, Some(r.header)),
        None => (
            Micro::from_scene(scene)
                .with_context(|| format!("setting up {}", source.display_name()))?,
            None,
        ),
    };
    let windows_done = resumed.as_ref().map_or(0, |h| h.windows_done);
    let bus = Bus::new(Process::Micro, run_id, stop.clone())?;
    let coupler_life = bus.subscriber(COUPLER_LIFECYCLE)?;
    let life = Rc::new(RefCell::new(
        LifecyclePublisher::new(&bus, schemas::VERSION)?.for_scene(&source.text),
    ));
    let mut channels = Channels::open(&bus, scene)?;
    announce(
        &life,
        &mut channels,
        &stop,
        resumed.as_ref(),
        ckpt.resumed_from.as_deref(),
        sim.time_s(),
    )?;
    // started by hand, it says what it waits for and, at the end, what it did
    let by_hand = schemas::lifecycle::started_by_hand();
    if by_hand {
        eprintln!(
            "micro-dpm: scene {} (run id {run_id}): waiting for the coupler (`coupler live SCENE --run-id {run_id} --attach`)",
            scene.scene.name
        );
    }
    // nothing else until the coupler's subscribers are connected
    schemas::lifecycle::await_attached(&bus, &coupler_life, Process::Micro, &stop)?;
    let wall = std::time::Instant::now();
    if by_hand {
        eprintln!(
            "micro-dpm: the coupler is attached; {} windows to t = {} s",
            scene.windows() - windows_done,
            scene.time.end_s
        );
    }
    let bar = progress(&mut sim, &life, by_hand, scene.time.end_s);
    if resumed.is_none() {
        channels.run.send(0, &describe(&sim, scene, run_id))?;
    }

    // What stops the run, asked between windows and after every flow step
    // (every CHECK_EVERY events of the well-mixed sampler) inside them:
    // Ctrl-C at once, the coupler's death or failure within PEER_CHECK.
    let halt: RefCell<Option<Halt>> = RefCell::new(None);
    let verdicts = RefCell::new(Vec::new());
    let mut last_check = std::time::Instant::now();
    let mut check = |_t_s: f64| -> Option<String> {
        let h = halt_now(&bus, &coupler_life, &stop, &mut last_check, &verdicts)?;
        let why = h.reason();
        *halt.borrow_mut() = Some(h);
        Some(why)
    };
    let mut result = Ok(());
    if windows_done == 0 {
        result = warm_up(&mut sim, scene, &mut ckpt, &mut channels, &life, &mut check)?;
    }
    let mut k = windows_done;
    if result.is_ok() {
        (result, k) = run_windows(
            &mut sim,
            scene,
            windows_done,
            &mut ckpt,
            &mut channels,
            &life,
            &verdicts,
            &mut check,
        )?;
    }
    if let Err(e) = result {
        return stopped(
            e,
            halt.take(),
            &mut life.borrow_mut(),
            &coupler_life,
            channels.counts(),
            sim.time_s(),
        );
    }
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    finish(
        &life,
        &coupler_life,
        &channels,
        sim.time_s(),
        by_hand.then(|| Done {
            windows: k - windows_done,
            wall_s: wall.elapsed().as_secs_f64(),
            stopped_early: k < scene.windows(),
        }),
    )
}

/// What a run started by hand says it did at the end.
struct Done {
    windows: u32,
    wall_s: f64,
    /// The coupler's policy stopped the micro side before the scene's end.
    stopped_early: bool,
}

/// Says Finished and waits for the coupler's acknowledgement: without it
/// the recording may lack the last messages (said on stderr), which is not
/// a success.
fn finish(
    life: &RefCell<LifecyclePublisher>,
    coupler_life: &schemas::bus::Subscriber<schemas::messages::Lifecycle>,
    channels: &Channels,
    t_s: f64,
    by_hand: Option<Done>,
) -> Result<ExitCode> {
    let acknowledged = life.borrow_mut().send_last(
        LifecycleEvent::Finished,
        t_s,
        "",
        channels.counts(),
        coupler_life,
    )?;
    if !acknowledged {
        return Ok(ExitCode::from(1));
    }
    if let Some(done) = by_hand {
        eprintln!(
            "micro-dpm: finished: {} windows to t = {t_s} s in {:.1} s{}",
            done.windows,
            done.wall_s,
            if done.stopped_early {
                " (the coupler's policy stopped the micro side)"
            } else {
                ""
            }
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Waits (one deadline for the three) until the coupler subscribes to the
/// lifecycle, run and statistics channels, sets a resumed run's channels to
/// go on where its checkpoint left them, and says Started.
fn announce(
    life: &RefCell<LifecyclePublisher>,
    channels: &mut Channels,
    stop: &Arc<AtomicBool>,
    resumed: Option<&schemas::checkpoint::Header>,
    started_from: Option<&str>,
    t_s: f64,
) -> Result<()> {
    // one deadline for the three waits (they were 30 s each, one after another)
    let deadline = std::time::Instant::now() + schemas::bus::CONNECT_TIMEOUT;
    life.borrow()
        .publisher()
        .wait_for_subscribers_by(stop, deadline, &mut || None)?;
    channels
        .run
        .wait_for_subscribers_by(stop, deadline, &mut || None)?;
    channels
        .stats
        .wait_for_subscribers_by(stop, deadline, &mut || None)?;
    // a resumed run's channels go on where the checkpoint left them
    if let Some(h) = resumed {
        let at = |topic: &str| h.published_on(topic);
        channels.resume_at(at);
        let life_topic = life.borrow().publisher().topic();
        life.borrow_mut().resume_at(at(life_topic));
    }
    life.borrow_mut().send(
        LifecycleEvent::Started,
        t_s,
        &started_from
            .map(|w| format!("resumed from checkpoint {w}"))
            .unwrap_or_default(),
        vec![],
    )?;
    Ok(())
}

/// The micro side's publishers: the run description, the statistics
/// windows and, when the scene takes snapshots, the particles and the gas.
struct Channels {
    run: schemas::bus::Publisher<RunDescription>,
    stats: schemas::bus::Publisher<schemas::messages::StatsWindow>,
    snapshots: Option<(
        schemas::bus::Publisher<schemas::foxglove::PointCloud>,
        schemas::bus::Publisher<schemas::foxglove::Grid>,
    )>,
}

impl Channels {
    fn open(bus: &Bus, scene: &schemas::scene::Scene) -> Result<Self> {
        let snapshots = scene.bed.as_ref().is_some_and(|b| b.snapshot_every_s > 0.0);
        Ok(Channels {
            run: bus.publisher(RUN)?,
            stats: bus.publisher(STATS)?,
            snapshots: if snapshots {
                Some((bus.publisher(PARTICLES)?, bus.publisher(GAS)?))
            } else {
                None
            },
        })
    }

    /// Each channel goes on from what `at(topic)` says it had published.
    fn resume_at(&mut self, at: impl Fn(&str) -> u64) {
        self.run.resume_at(at(RUN.name));
        self.stats.resume_at(at(STATS.name));
        if let Some((p, g)) = self.snapshots.as_mut() {
            p.resume_at(at(PARTICLES.name));
            g.resume_at(at(GAS.name));
        }
    }

    /// What each channel has published.
    fn counts(&self) -> Vec<TopicCount> {
        let count = |topic: &str, count: u64| TopicCount {
            topic: topic.into(),
            count,
        };
        let mut c = vec![
            count(self.run.topic(), self.run.published()),
            count(self.stats.topic(), self.stats.published()),
        ];
        if let Some((p, g)) = &self.snapshots {
            c.push(count(p.topic(), p.published()));
            c.push(count(g.topic(), g.published()));
        }
        c
    }

    /// Sends the bed's snapshots taken since the last call: particles and gas.
    fn publish_snapshots(&mut self, sim: &mut Micro) -> Result<()> {
        if let (Some(bed), Some((p, g))) = (sim.bed_mut(), self.snapshots.as_mut()) {
            let grid = bed.gas.grid;
            let depth_m = bed.spheres.size.y;
            for s in bed.snapshots.drain(..) {
                p.send(
                    s.t_ns,
                    &schemas::foxglove::particle_cloud(&s.particles, s.t_ns),
                )?;
                let fields: [(&str, &[f32]); 3] = [
                    ("porosity", &s.porosity),
                    ("gas_speed_m_s", &s.gas_speed_m_s),
                    ("pressure_pa", &s.pressure_pa),
                ];
                g.send(
                    s.t_ns,
                    &schemas::foxglove::gas_grid(
                        (grid.nx, grid.dx, grid.dz),
                        depth_m,
                        &fields,
                        s.t_ns,
                    ),
                )?;
            }
        }
        Ok(())
    }

    /// The counts with the lifecycle channel's, as a checkpoint keeps them.
    fn published(&self, life: &LifecyclePublisher) -> Vec<TopicCount> {
        let mut c = self.counts();
        c.push(TopicCount {
            topic: life.publisher().topic().into(),
            count: life.publisher().published(),
        });
        c
    }
}

/// The run's description, the first message on its channel.
fn describe(sim: &Micro, scene: &schemas::scene::Scene, run_id: &str) -> RunDescription {
    RunDescription {
        run_id: run_id.to_owned(),
        scene_name: scene.scene.name.clone(),
        model: scene.scene.model.name().to_owned(),
        seed: scene.scene.seed,
        v0_m3: scene.v0_m3(),
        bed: sim.geometry(),
        initial: sim.class_counts(),
        statistics_from_s: scene.time.statistics_from_s,
        aggregation_from_s: scene.time.aggregation_from_s,
        end_s: scene.time.end_s,
        window_s: scene.time.window_s,
        windows: scene.windows(),
    }
}

/// A bed shows a bar of its own when started by hand on a terminal
/// (`coupler live` shows one for the whole run), and tells the coupler its
/// sim time once a second (Heartbeat) so that the coupler's bar moves
/// within long windows.
fn progress(
    sim: &mut Micro,
    life: &Rc<RefCell<LifecyclePublisher>>,
    by_hand: bool,
    end_s: f64,
) -> Option<indicatif::ProgressBar> {
    use std::io::IsTerminal;
    let bar_shown = by_hand && std::io::stderr().is_terminal();
    sim.bed_mut().map(|bed| {
        let (bar, mut draw) = micro_dpm::bed::progress::bar(end_s, !bar_shown);
        let life = life.clone();
        let mut last = std::time::Instant::now();
        bed.on_progress = Some(Box::new(move |p| {
            draw(p);
            if last.elapsed() >= std::time::Duration::from_secs(1) {
                last = std::time::Instant::now();
                let _ = life
                    .borrow_mut()
                    .send(LifecycleEvent::Heartbeat, p.t_s, "", vec![]);
            }
        }));
        bar
    })
}

/// The warm-up before the statistics start: simulate, publish nothing but
/// snapshots; checkpoints at the multiples of the interval. The outer
/// error is a channel's, the inner the micro model's.
fn warm_up(
    sim: &mut Micro,
    scene: &schemas::scene::Scene,
    ckpt: &mut Checkpointer<Micro>,
    channels: &mut Channels,
    life: &RefCell<LifecyclePublisher>,
    check: micro_dpm::bed::StopCheck,
) -> Result<std::result::Result<(), BedError>> {
    for t in scene.warm_up_checkpoints_s() {
        if sim.time_s() >= t {
            continue;
        }
        if let Err(e) = sim.warm_up_checked(t, check) {
            return Ok(Err(e));
        }
        // the checkpoint first, holding the snapshots not yet sent:
        // everything it counts as published went out an interval ago, so
        // the recording has it whenever the run dies (a resumed run sends
        // the held ones)
        ckpt.write(0, sim.time_s(), channels.published(&life.borrow()), &*sim);
        channels.publish_snapshots(sim)?;
    }
    if scene.time.statistics_from_s > 0.0
        && let Err(e) = sim.warm_up_checked(scene.time.statistics_from_s, check)
    {
        return Ok(Err(e));
    }
    channels.publish_snapshots(sim)?;
    Ok(Ok(()))
}

/// The statistics windows from `from`: each simulated, published, judged
/// by the coupler when the scene's policy asks, and checkpointed. Returns
/// the micro model's result and the windows done.
#[allow(clippy::too_many_arguments)]
fn run_windows(
    sim: &mut Micro,
    scene: &schemas::scene::Scene,
    from: u32,
    ckpt: &mut Checkpointer<Micro>,
    channels: &mut Channels,
    life: &RefCell<LifecyclePublisher>,
    verdicts: &RefCell<Vec<(f64, bool)>>,
    check: &mut dyn FnMut(f64) -> Option<String>,
) -> Result<(std::result::Result<(), BedError>, u32)> {
    let awaits_verdicts = scene.coupler.micro_policy.awaits_verdicts();
    let stopped = |sim: &Micro, reason: String| BedError::Stopped {
        t_s: sim.time_s(),
        reason,
    };
    let mut k = from;
    while k < scene.windows() {
        if let Some(why) = check(sim.time_s()) {
            return Ok((Err(stopped(sim, why)), k));
        }
        let t1 = scene.window_start_s(k + 1);
        let aggregate = scene.window_start_s(k) >= scene.time.aggregation_from_s;
        let window = match sim.run_window_checked(k, t1, aggregate, check) {
            Ok(window) => window,
            Err(e) => return Ok((Err(e), k + 1)),
        };
        channels.publish_snapshots(sim)?;
        channels.stats.send(schemas::sim_time_ns(t1), &window)?;
        // the coupler's verdict before anything else: the checkpoint after
        // it is of a run that goes on
        if awaits_verdicts {
            match await_verdict(t1, verdicts, check) {
                Ok(false) => {}
                Ok(true) => return Ok((Ok(()), k + 1)),
                Err(why) => return Ok((Err(stopped(sim, why)), k + 1)),
            }
        }
        if scene.checkpoint_after_window(k) {
            ckpt.write(
                k + 1,
                sim.time_s(),
                channels.published(&life.borrow()),
                &*sim,
            );
        }
        k += 1;
    }
    Ok((Ok(()), k))
}

/// The run stopped before its end: by Ctrl-C (exit 130), the coupler's
/// death or failure, or a fault of the micro model; each said on the
/// lifecycle channel (acknowledged where the coupler is there to).
fn stopped(
    e: BedError,
    halt: Option<Halt>,
    life: &mut LifecyclePublisher,
    coupler_life: &schemas::bus::Subscriber<schemas::messages::Lifecycle>,
    counts: Vec<TopicCount>,
    now_s: f64,
) -> Result<ExitCode> {
    let t_s = match &e {
        BedError::Stopped { t_s, .. } => *t_s,
        _ => now_s,
    };
    match halt {
        Some(Halt::Interrupted) => {
            life.send_last(
                LifecycleEvent::Failed,
                t_s,
                "interrupted (Ctrl-C)",
                counts,
                coupler_life,
            )?;
            Ok(ExitCode::from(130))
        }
        Some(Halt::PeerLost(why)) => {
            let _ = life.send(LifecycleEvent::PeerLost, t_s, &why, counts);
            anyhow::bail!("{why}; stopping at t = {t_s} s")
        }
        Some(Halt::CouplerFailed(why)) => {
            life.send_last(LifecycleEvent::Failed, t_s, &why, counts, coupler_life)?;
            anyhow::bail!(why)
        }
        None => fail(life, coupler_life, t_s, e, counts),
    }
}

/// The micro model failed (a numerical fault): say so on the lifecycle
/// channel, wait for the coupler's acknowledgement, exit non-zero.
fn fail(
    life: &mut LifecyclePublisher,
    coupler_life: &schemas::bus::Subscriber<schemas::messages::Lifecycle>,
    t_s: f64,
    e: BedError,
    counts: Vec<TopicCount>,
) -> Result<ExitCode> {
    let why = format!("the micro model stopped at t = {t_s:.4} s: {e}");
    let _ = life.send_last(LifecycleEvent::Failed, t_s, &why, counts, coupler_life);
    Err(anyhow::Error::new(e).context(format!("the micro model stopped at t = {t_s:.4} s")))
}

/// Why a run stops before its end, other than a fault of its own.
enum Halt {
    Interrupted,
    PeerLost(String),
    CouplerFailed(String),
}

impl Halt {
    fn reason(&self) -> String {
        match self {
            Halt::Interrupted => "interrupted (Ctrl-C)".into(),
            Halt::PeerLost(why) | Halt::CouplerFailed(why) => why.clone(),
        }
    }
}

/// Ctrl-C (a flag: every call), the coupler's node gone (at most every
/// [`schemas::bus::PEER_CHECK`]) or its `failed` message.
/// Keeps the coupler's verdicts (window end, whether to stop) as they come.
fn halt_now(
    bus: &Bus,
    coupler_life: &schemas::bus::Subscriber<schemas::messages::Lifecycle>,
    stop: &AtomicBool,
    last_check: &mut std::time::Instant,
    verdicts: &RefCell<Vec<(f64, bool)>>,
) -> Option<Halt> {
    if stop.load(Ordering::Relaxed) {
        return Some(Halt::Interrupted);
    }
    // the coupler's word is read at every call (a verdict is waited for),
    // its death looked for every PEER_CHECK
    while let Ok(Some(m)) = coupler_life.try_recv() {
        match m.message.event {
            LifecycleEvent::Failed => {
                return Some(Halt::CouplerFailed(format!(
                    "the coupler failed: {}",
                    m.message.reason
                )));
            }
            LifecycleEvent::MicroContinue | LifecycleEvent::MicroStop => {
                let stop = m.message.event == LifecycleEvent::MicroStop;
                verdicts.borrow_mut().push((m.message.sim_time_s, stop));
            }
            _ => {}
        }
    }
    if last_check.elapsed() < schemas::bus::PEER_CHECK {
        return None;
    }
    if let Some(dead) = bus.lost_peer_every(&[Process::Coupler], last_check) {
        return Some(Halt::PeerLost(format!(
            "{} died (its iceoryx2 node is {}: killed?)",
            dead.0.name(),
            dead.1
        )));
    }
    None
}

/// Under `coupler.micro_policy = "until-converged"`: waits for the
/// coupler's verdict on the window ending at `t1_s`; `Ok(true)`: stop.
fn await_verdict(
    t1_s: f64,
    verdicts: &RefCell<Vec<(f64, bool)>>,
    check: &mut dyn FnMut(f64) -> Option<String>,
) -> std::result::Result<bool, String> {
    loop {
        if let Some(why) = check(t1_s) {
            return Err(why);
        }
        let mut v = verdicts.borrow_mut();
        if let Some(i) = v
            .iter()
            .position(|&(t, _)| (t - t1_s).abs() <= 1e-9 * t1_s.max(1.0))
        {
            let (_, stop) = v.remove(i);
            return Ok(stop);
        }
        drop(v);
        std::thread::sleep(std::time::Duration::from_micros(100));
    }
}

schemas::every_argument_has_help!(Cli);
