//! `macro-pbe run`: the live solve on the bus. The solver starts from the
//! run's description (or a checkpoint), advances by each kernel update the
//! coupler feeds, publishes one size-distribution snapshot per update, and
//! writes a checkpoint at the scene's boundaries; it stops when every
//! window is answered, and says on the lifecycle channel why it stops.

use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use schemas::bus::{Bus, Publisher, Subscriber};
use schemas::checkpoint::{Checkpoint, Checkpointer};
use schemas::lifecycle::LifecyclePublisher;
use schemas::messages::{
    KernelUpdate, Lifecycle, LifecycleEvent, PsdSnapshot, RunDescription, TopicCount,
};
use schemas::scene::{MacroSpec, Scene, SceneSource};
use schemas::topics::{COUPLER_LIFECYCLE, KERNEL, PSD, Process, RUN};

use macro_pbe::kernels::Shape;
use macro_pbe::solver::{PbeSolver, SolverConfig, SolverState};

/// What macro-pbe's checkpoint holds: the run's description (a resumed
/// run is not sent it again) and the solver.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct MacroState {
    run: RunDescription,
    solver: SolverState,
}

use macro_pbe::solver::{classes, solver_for};

/// The solver configuration for a run, from the `[macro]` settings.
fn config_for(spec: &MacroSpec, run: &RunDescription) -> SolverConfig {
    SolverConfig::from_spec(spec, classes(run))
}

/// What macro-pbe hears and says on the bus.
struct Channels {
    bus: Bus,
    run: Subscriber<RunDescription>,
    kernel: Subscriber<KernelUpdate>,
    coupler_life: Subscriber<Lifecycle>,
    life: LifecyclePublisher,
    psd: Publisher<PsdSnapshot>,
}

impl Channels {
    fn open(source: &SceneSource, run_id: &str, stop: Arc<AtomicBool>) -> Result<Self> {
        let bus = Bus::new(Process::Macro, run_id, stop)?;
        Ok(Channels {
            run: bus.subscriber(RUN)?,
            kernel: bus.subscriber(KERNEL)?,
            coupler_life: bus.subscriber(COUPLER_LIFECYCLE)?,
            life: LifecyclePublisher::new(&bus, schemas::VERSION)?.for_scene(&source.text),
            psd: bus.publisher(PSD)?,
            bus,
        })
    }

    /// Waits (one deadline for both) until the coupler listens on the
    /// lifecycle and snapshot channels.
    fn wait_for_coupler(&self, stop: &AtomicBool) -> Result<()> {
        let deadline = Instant::now() + schemas::bus::CONNECT_TIMEOUT;
        self.life
            .publisher()
            .wait_for_subscribers_by(stop, deadline, &mut || None)?;
        self.psd
            .wait_for_subscribers_by(stop, deadline, &mut || None)?;
        Ok(())
    }

    /// The snapshot channel's count, for a lifecycle message (which adds its own).
    fn counts(&self) -> Vec<TopicCount> {
        vec![TopicCount {
            topic: self.psd.topic().into(),
            count: self.psd.published(),
        }]
    }

    /// Both channels' counts, for a checkpoint.
    fn published(&self) -> Vec<TopicCount> {
        let mut c = self.counts();
        c.push(TopicCount {
            topic: self.life.publisher().topic().into(),
            count: self.life.publisher().published(),
        });
        c
    }

    /// Sends the process's last lifecycle message and waits for the
    /// coupler to have recorded it and all before it; whether it did.
    fn send_last(&mut self, event: LifecycleEvent, t_s: f64, reason: &str) -> Result<bool> {
        let counts = self.counts();
        Ok(self
            .life
            .send_last(event, t_s, reason, counts, &self.coupler_life)?)
    }
}

/// Where the live solve stands.
#[derive(Default)]
struct Progress {
    /// The solver and the run's description, once it came (or from the checkpoint).
    solver: Option<(PbeSolver, RunDescription)>,
    /// Kernel updates answered.
    updates: u64,
    /// Some(n): the coupler finished after publishing n kernel updates.
    coupler_done: Option<u64>,
}

impl Progress {
    fn time_s(&self) -> f64 {
        self.solver.as_ref().map_or(0.0, |(s, _)| s.time_s())
    }

    /// Every window of the run answered.
    fn complete(&self) -> bool {
        self.solver
            .as_ref()
            .is_some_and(|(_, run)| run.windows as u64 == self.updates)
    }
}

/// How a pass over the kernel updates ended.
enum Answered {
    /// This many updates answered (0: none had come).
    Updates(usize),
    /// A solve was cut short by Ctrl-C.
    Interrupted,
}

/// `macro-pbe run`: the live solve of run `run_id`.
pub fn live(
    source: &SceneSource,
    run_id: &str,
    mut ckpt: Checkpointer<MacroState>,
    stop: Arc<AtomicBool>,
) -> Result<ExitCode> {
    let scene = &source.scene;
    // a long solve stops at its next step on Ctrl-C
    macro_pbe::integrate::interrupt_on(stop.clone());
    let mut ch = Channels::open(source, run_id, stop.clone())?;
    let by_hand = schemas::lifecycle::started_by_hand();
    if by_hand {
        eprintln!(
            "macro-pbe: scene {} (run id {run_id}): waiting for the coupler (`coupler live SCENE --run-id {run_id} --attach`, or a recording played with `coupler play RUN.mcap --run-id {run_id}`)",
            scene.scene.name
        );
    }
    let wall = Instant::now();
    ch.wait_for_coupler(&stop)?;
    let (mut progress, started) = resume(&mut ckpt, &mut ch, scene)?;
    ch.life
        .send(LifecycleEvent::Started, progress.time_s(), &started, vec![])?;
    let mut last_check = Instant::now();
    loop {
        if let Some(dead) = ch.bus.lost_peer_every(&[Process::Coupler], &mut last_check) {
            let t = progress.time_s();
            let why = format!(
                "{} died (its iceoryx2 node is {}: killed?)",
                dead.0.name(),
                dead.1
            );
            let _ = ch.life.send(LifecycleEvent::PeerLost, t, &why, ch.counts());
            bail!("{why}; stopping at t = {t} s");
        }
        if stop.load(Ordering::Relaxed) {
            ch.send_last(
                LifecycleEvent::Failed,
                progress.time_s(),
                "interrupted (Ctrl-C)",
            )?;
            return Ok(ExitCode::from(130));
        }
        // lifecycle first: every update sent before the coupler's last word is then already queued
        hear_coupler(&mut ch, &mut progress)?;
        if progress.solver.is_none()
            && let Some(r) = ch.run.try_recv()?
        {
            start(&mut ckpt, &ch, scene, &mut progress, r.message)?;
        }
        let answered = match answer_updates(&mut ckpt, &mut ch, scene, &mut progress, &stop)? {
            // said as an interruption at the top of the loop
            Answered::Interrupted => continue,
            Answered::Updates(n) => n,
        };
        // every window answered: done (the coupler speaks last)
        if progress.complete() {
            break;
        }
        if let Some(sent) = progress.coupler_done
            && answered == 0
        {
            if progress.updates != sent {
                let why = format!(
                    "the coupler sent {sent} kernel updates but {} arrived",
                    progress.updates
                );
                ch.send_last(LifecycleEvent::Failed, progress.time_s(), &why)?;
                bail!(why);
            }
            break;
        }
        if answered == 0 {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
    let t = progress.time_s();
    // finished, but with no acknowledgement the recording may lack the
    // last messages (said on stderr): not a success
    if !ch.send_last(LifecycleEvent::Finished, t, "")? {
        return Ok(ExitCode::from(1));
    }
    if by_hand {
        eprintln!(
            "macro-pbe: finished: {} kernel updates to t = {t} s ({}) in {:.1} s",
            progress.updates,
            progress
                .solver
                .as_ref()
                .map_or_else(|| "no solver".to_owned(), |(s, _)| s.config_label()),
            wall.elapsed().as_secs_f64()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// A resumed run starts from the checkpoint's solver, its channels going
/// on where the checkpoint left them; a new one waits for the run's
/// description. Returns the progress and what the Started message says.
fn resume(
    ckpt: &mut Checkpointer<MacroState>,
    ch: &mut Channels,
    scene: &Scene,
) -> Result<(Progress, String)> {
    let Some(Checkpoint { header, state }) = ckpt.resumed.take() else {
        return Ok((Progress::default(), String::new()));
    };
    ch.psd.resume_at(header.published_on(PSD.name));
    let life_topic = ch.life.publisher().topic().to_owned();
    ch.life.resume_at(header.published_on(&life_topic));
    let config = config_for(&scene.macro_solver, &state.run);
    let solver = PbeSolver::from_state(config, Shape::Shear, state.run.v0_m3, state.solver)?;
    let started = format!(
        "resumed from checkpoint {}",
        ckpt.resumed_from.as_deref().unwrap_or("?")
    );
    let progress = Progress {
        solver: Some((solver, state.run)),
        updates: u64::from(header.windows_done),
        coupler_done: None,
    };
    Ok((progress, started))
}

/// Reads the coupler's lifecycle channel: its end (with the number of
/// kernel updates it sent) is noted; its failure ends this run too.
fn hear_coupler(ch: &mut Channels, progress: &mut Progress) -> Result<()> {
    while let Some(m) = ch.coupler_life.try_recv()? {
        match m.message.event {
            LifecycleEvent::Finished => {
                let sent = m.message.published.iter().find(|c| c.topic == KERNEL.name);
                progress.coupler_done = Some(sent.map_or(0, |c| c.count));
            }
            LifecycleEvent::Failed => {
                let why = format!("the coupler failed: {}", m.message.reason);
                ch.send_last(LifecycleEvent::Failed, progress.time_s(), &why)?;
                bail!(why);
            }
            _ => {}
        }
    }
    Ok(())
}

/// The run's description came: the solver from its start, and the
/// boundary before the first window, which a checkpoint of the micro
/// side's warm-up needs.
fn start(
    ckpt: &mut Checkpointer<MacroState>,
    ch: &Channels,
    scene: &Scene,
    progress: &mut Progress,
    run: RunDescription,
) -> Result<()> {
    let s = solver_for(&scene.macro_solver, &run)?;
    if !scene.warm_up_checkpoints_s().is_empty() {
        let state = MacroState {
            run: run.clone(),
            solver: s.state(),
        };
        ckpt.write(0, s.time_s(), ch.published(), &state);
    }
    progress.solver = Some((s, run));
    Ok(())
}

/// Advances the solver by every kernel update that has come, publishing a
/// snapshot for each and checkpointing at the scene's boundaries.
fn answer_updates(
    ckpt: &mut Checkpointer<MacroState>,
    ch: &mut Channels,
    scene: &Scene,
    progress: &mut Progress,
    stop: &AtomicBool,
) -> Result<Answered> {
    let Some((s, run)) = progress.solver.as_mut() else {
        return Ok(Answered::Updates(0));
    };
    let mut answered = 0;
    while let Some(u) = ch.kernel.try_recv()? {
        let snap = match s.advance(&u.message) {
            Ok(snap) => snap,
            Err(_) if stop.load(Ordering::Relaxed) => return Ok(Answered::Interrupted),
            Err(e) => {
                ch.send_last(LifecycleEvent::Failed, s.time_s(), &e.to_string())?;
                return Err(e.into());
            }
        };
        ch.psd.send(u.header.log_time_ns, &snap)?;
        progress.updates += 1;
        answered += 1;
        if scene.checkpoint_after_window(u.message.window) {
            let state = MacroState {
                run: run.clone(),
                solver: s.state(),
            };
            ckpt.write(progress.updates as u32, s.time_s(), ch.published(), &state);
        }
    }
    Ok(Answered::Updates(answered))
}
