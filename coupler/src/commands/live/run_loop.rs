//! The coupler's loop: connect the peers, then receive, fit, feed, watch
//! the peers and stop, until the run ends.

use super::*;

use schemas::messages::{Comparison, KernelUpdate};

/// The coupler's poll interval while messages come, once none has come
/// for [`IDLE_AFTER`], and once none has come for [`ASLEEP_AFTER`].
pub(super) const POLL_BUSY: Duration = Duration::from_micros(100);
pub(super) const POLL_IDLE: Duration = Duration::from_millis(2);
pub(super) const POLL_ASLEEP: Duration = Duration::from_millis(10);
pub(super) const IDLE_AFTER: Duration = Duration::from_millis(20);
pub(super) const ASLEEP_AFTER: Duration = Duration::from_millis(100);

/// Runs the coupled run to its end (or its failure, or Ctrl-C).
pub(super) fn run_loop(
    args: &LiveArgs,
    bus: &Bus,
    scene_path: &Path,
    rec: &mut Recorder,
    stop: &Arc<AtomicBool>,
    checkpoints: Option<PathBuf>,
    resume: Option<crate::commands::resume::Resume>,
) -> Result<(ExitCode, RunState)> {
    let mut run = Coupling::start(args, bus, scene_path, rec, stop, checkpoints, resume)?;
    let progress = progress_bar(
        args.quiet,
        args.scene.scene.time.end_s,
        run.state.sim_time_s,
    );
    let mut last_work = Instant::now();
    loop {
        let worked = run.receive_and_feed()?;
        progress.set_position((run.state.sim_time_s * 1000.0) as u64);
        if run.watch(worked)? {
            break;
        }
        // polls every 100 µs while messages come (the exchanges of a fast
        // scene are lock-step), every 2 ms once nothing has come for 20 ms,
        // every 10 ms once nothing has come for 0.1 s (a bed sends
        // a window a minute: polling at 100 µs throughout cost a tenth of
        // a core, at 2 ms ~3 % of one, each poll asking every channel)
        // (and every 100 µs while the run stops: its peers' exits are
        // waited for)
        let idle = last_work.elapsed();
        if worked {
            last_work = Instant::now();
        } else if idle < IDLE_AFTER || run.stopping() {
            std::thread::sleep(POLL_BUSY);
        } else if idle < ASLEEP_AFTER {
            std::thread::sleep(POLL_IDLE);
        } else {
            std::thread::sleep(POLL_ASLEEP);
        }
    }
    progress.finish_and_clear();
    run.end()
}

/// Everything the loop works with.
struct Coupling<'a> {
    args: &'a LiveArgs,
    bus: &'a Bus,
    rec: &'a mut Recorder,
    stop: &'a Arc<AtomicBool>,
    ck: Checkpointer<CouplerState>,
    subs: Vec<RawSubscriber>,
    life: LifecyclePublisher,
    kernel_pub: Publisher<KernelUpdate>,
    comparison_pub: Publisher<Comparison>,
    peers: Vec<Peer>,
    acks: Acks,
    feeder: Feeder,
    state: RunState,
    /// The scene's statistics windows.
    windows: u32,
    /// The boundary before the first window is written (or there is none
    /// to write).
    first_boundary_written: bool,
    coupler_finished: bool,
    interrupted_at: Option<Instant>,
    /// Asked to stop (Failed published): peers get a moment to stop on
    /// their own.
    failed_at: Option<Instant>,
    last_check: Instant,
    lost_peer: Option<Process>,
}

/// The peers, started as children (or, `--attach`, the command each
/// waits to be started with, said on stderr).
fn start_peers(
    args: &LiveArgs,
    scene_path: &Path,
    checkpoint_args: &[std::ffi::OsString],
) -> Result<Vec<Peer>> {
    let mut peers = Vec::new();
    if !args.attach {
        for p in [Process::Macro, Process::Micro] {
            peers.push(spawn(
                p,
                &args.scene,
                &args.run_id,
                scene_path,
                checkpoint_args,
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
    Ok(peers)
}

/// A new run's state: the convergence test where the micro policy awaits
/// its verdicts, and the coupler's version.
fn fresh_state(scene: &schemas::scene::Scene) -> RunState {
    let mut state = RunState::default();
    if scene.coupler.micro_policy.awaits_verdicts() {
        state.convergence = Some(coupler::estimators::convergence::Convergence::new(
            scene.coupler.converged_within,
            scene.time.aggregation_from_s,
            scene.time.end_s,
        ));
    }
    state
        .versions
        .insert("coupler".into(), schemas::VERSION.into());
    state
}

impl<'a> Coupling<'a> {
    /// Opens the coupler's channels, starts the peers (or waits for them,
    /// `--attach`), waits for them to connect, and restores a resumed
    /// run's state.
    fn start(
        args: &'a LiveArgs,
        bus: &'a Bus,
        scene_path: &Path,
        rec: &'a mut Recorder,
        stop: &'a Arc<AtomicBool>,
        checkpoints: Option<PathBuf>,
        resume: Option<crate::commands::resume::Resume>,
    ) -> Result<Self> {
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

        let mut peers = start_peers(args, scene_path, &checkpoint_args)?;
        let mut acks = Acks::for_scene(&args.scene.text);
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
            abandon(&mut peers, &subs, rec, &mut acks, &mut life)?;
            return Err(e.into());
        }
        let mut feeder = Feeder::for_scene(scene);
        let mut state = fresh_state(scene);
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
        // checkpoints are written in lockstep only, so a resumed run is in it
        if scene.coupler.micro_policy == schemas::scene::MicroPolicy::Bursts {
            state.bursts = Some(super::bursts::Bursts::new(state.windows_seen));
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
        let first_boundary_written =
            resumed || !ck.enabled() || scene.warm_up_checkpoints_s().is_empty();
        Ok(Coupling {
            args,
            bus,
            rec,
            stop,
            ck,
            subs,
            life,
            kernel_pub,
            comparison_pub,
            peers,
            acks,
            feeder,
            state,
            windows: scene.windows(),
            first_boundary_written,
            coupler_finished: false,
            interrupted_at: None,
            failed_at: None,
            last_check: Instant::now(),
            lost_peer: None,
        })
    }

    /// Whether the coupler still fits and feeds: once stopping, it
    /// records but feeds no more.
    fn feeding(&self) -> bool {
        self.interrupted_at.is_none()
            && self.failed_at.is_none()
            && !self.stop.load(Ordering::Relaxed)
    }

    /// One pass over the channels: records everything waiting, fits one
    /// statistics window, sends the kernel updates flow control allows,
    /// writes a checkpoint whose boundary is complete, answers the peers.
    /// Returns whether there was anything to do.
    fn receive_and_feed(&mut self) -> Result<bool> {
        let scene = &self.args.scene.scene;
        let mut worked = false;
        let feeding = self.feeding();
        let mut out = Outputs {
            feeder: &mut self.feeder,
            kernel_pub: &mut self.kernel_pub,
            comparison_pub: &mut self.comparison_pub,
            rec: self.rec,
        };
        let state = &mut self.state;
        for sub in &self.subs {
            while let Some(sent) = sub.try_recv()? {
                worked = true;
                if sub.channel().topic == STATS.name {
                    let now = schemas::wall_clock_ns();
                    state
                        .stats_latency_ns
                        .push(now.saturating_sub(sent.header.publish_time_ns));
                }
                out.rec.record(sub.channel(), &sent)?;
                self.acks.note(sub.channel().topic, &sent)?;
                if sub.channel().topic == STATS.name {
                    // fitted below, one per pass: recording and acks never
                    // wait behind the estimators
                    state.pending_stats.push_back(sent);
                    continue;
                }
                let topic = sub.channel().topic;
                handle(topic, &sent, state, &mut out, scene, feeding)?;
            }
        }
        if !self.first_boundary_written && state.run.is_some() && state.windows_seen == 0 {
            write_checkpoint(&self.ck, 0, state, out.feeder, out.rec, &self.acks)?;
            self.first_boundary_written = true;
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
            handle(STATS.name, &sent, state, &mut out, scene, feeding)?;
            let k = state.windows_seen.saturating_sub(1);
            // no boundary after the micro side's stop: it writes none
            if feeding && self.ck.enabled() && scene.checkpoint_after_window(k) && state.lockstep()
            {
                state.ckpt_wait = Some(k + 1);
            }
        }
        if self.interrupted_at.is_none() && self.failed_at.is_none() {
            for (t1_s, event, why) in std::mem::take(&mut state.pending_verdicts) {
                let sent = self.life.send(event, t1_s, &why, vec![])?;
                self.rec.record(COUPLER_LIFECYCLE.channel(), &sent)?;
                worked = true;
            }
            worked |= send_kernel_updates(state, &mut self.kernel_pub, self.rec)?;
        }
        if let Some(n) = state.ckpt_wait
            && state.psd_seen >= n
        {
            write_checkpoint(&self.ck, n, state, &self.feeder, self.rec, &self.acks)?;
            state.ckpt_wait = None;
        }
        self.acks.attach(&self.subs, &mut self.life, self.rec)?;
        self.acks.send(&mut self.life, self.rec)?;
        Ok(worked)
    }

    /// Watches the peers and the signal after a pass: a peer lost, a
    /// failure to announce, Ctrl-C, the end. Returns whether the loop ends.
    fn watch(&mut self, worked: bool) -> Result<bool> {
        self.notice_lost_peer()?;
        self.announce_failure()?;
        self.on_ctrl_c()?;
        if let Some(at) = self.interrupted_at {
            let peers_done = self.peers_done();
            if (peers_done && !worked) || at.elapsed() > SHUTDOWN_GRACE {
                // what the peers sent between this pass's drain and their exit
                drain_into(&self.subs, self.rec, &mut self.acks, &mut self.life)?;
                return Ok(true);
            }
        }
        if self.finish_if_done()? {
            return Ok(true);
        }
        if self.interrupted_at.is_none() && self.failed_at.is_none() && self.state.failure.is_none()
        {
            self.notice_missing_messages()?;
        }
        if self.interrupted_at.is_none() && self.failed_at.is_none() && self.state.failure.is_none()
        {
            self.notice_crashed_peer()?;
        }
        Ok(false)
    }

    /// Interrupted or failed: the run is on its way out.
    fn stopping(&self) -> bool {
        self.interrupted_at.is_some() || self.failed_at.is_some()
    }

    fn peers_done(&mut self) -> bool {
        self.peers
            .iter_mut()
            .all(|p| matches!(p.child.try_wait(), Ok(Some(_))))
    }

    /// A peer's iceoryx2 node dead (or gone: counted at its second
    /// sighting, see `lost_peer_every`).
    fn notice_lost_peer(&mut self) -> Result<()> {
        if self.state.failure.is_none()
            && !self.coupler_finished
            && let Some((dead, how)) = self
                .bus
                .lost_peer_every(&expected_peers(&self.state), &mut self.last_check)
        {
            self.fail_for_lost(dead, &format!("(its iceoryx2 node is {how}: killed?)"))?;
        }
        Ok(())
    }

    /// Records who died and how, and fails the run for it.
    fn fail_for_lost(&mut self, who: Process, how: &str) -> Result<()> {
        let why = peer_lost(
            who,
            how,
            &self.state,
            &mut self.life,
            self.rec,
            &self.kernel_pub,
            &self.comparison_pub,
        )?;
        self.state.failure = Some(why);
        Ok(())
    }

    /// A failure (a peer's, or one the coupler found) is published once;
    /// the peers told of it stop by themselves, and those that do not
    /// within half a second are interrupted.
    fn announce_failure(&mut self) -> Result<()> {
        if self.state.failure.is_some()
            && self.failed_at.is_none()
            && self.interrupted_at.is_none()
            && !self.stop.load(Ordering::Relaxed)
        {
            self.failed_at = Some(Instant::now());
            let why = self.state.failure.clone().unwrap_or_default();
            let sent = self.life.send(
                LifecycleEvent::Failed,
                self.state.sim_time_s,
                &why,
                published(&self.kernel_pub, &self.comparison_pub),
            )?;
            self.rec.record(COUPLER_LIFECYCLE.channel(), &sent)?;
        }
        if let Some(at) = self.failed_at
            && self.interrupted_at.is_none()
            && (self.peers_done() || at.elapsed() > Duration::from_millis(500))
        {
            self.interrupted_at = Some(Instant::now());
            interrupt(&mut self.peers);
        }
        Ok(())
    }

    /// Ctrl-C: said on the lifecycle channel, passed on to the peers.
    fn on_ctrl_c(&mut self) -> Result<()> {
        if self.stop.load(Ordering::Relaxed) && self.interrupted_at.is_none() {
            self.interrupted_at = Some(Instant::now());
            let sent = self.life.send(
                LifecycleEvent::Failed,
                self.state.sim_time_s,
                "interrupted (Ctrl-C)",
                published(&self.kernel_pub, &self.comparison_pub),
            )?;
            self.rec.record(COUPLER_LIFECYCLE.channel(), &sent)?;
            interrupt(&mut self.peers);
        }
        Ok(())
    }

    /// The normal end: both peers finished (and were acknowledged), every
    /// window was answered and compared; the coupler's word is the last.
    /// Returns whether the run is over.
    fn finish_if_done(&mut self) -> Result<bool> {
        let s = &self.state;
        if self.interrupted_at.is_none()
            && !self.coupler_finished
            && s.micro_finished.is_some()
            && s.macro_finished.is_some()
            && s.windows_seen == s.micro_windows(self.windows)
            && s.psd_seen == self.windows
        {
            let sent = self.life.send(
                LifecycleEvent::Finished,
                s.sim_time_s,
                "",
                published(&self.kernel_pub, &self.comparison_pub),
            )?;
            self.rec.record(COUPLER_LIFECYCLE.channel(), &sent)?;
            self.coupler_finished = true;
        }
        Ok(self.coupler_finished)
    }

    /// A peer that said its last word and then exited: everything it said
    /// it published must have arrived (a peer whose last messages were
    /// never acknowledged, e.g. while the coupler was stopped, takes
    /// unread samples with it).
    fn notice_missing_messages(&mut self) -> Result<()> {
        let attach = self.args.attach;
        let bus = self.bus;
        let exited: Vec<Process> = self
            .peers
            .iter_mut()
            .filter_map(|p| matches!(p.child.try_wait(), Ok(Some(_))).then_some(p.process))
            .chain(
                attach
                    .then_some([Process::Micro, Process::Macro])
                    .into_iter()
                    .flatten()
                    .filter(|&p| bus.peer_gone(p).is_some()),
            )
            .collect();
        match missing_from_exited(&self.state, &exited, self.rec) {
            Some(why)
                if self
                    .state
                    .short_since
                    .is_some_and(|t| t.elapsed() > SHORT_CONFIRM) =>
            {
                let sent =
                    self.life
                        .send(LifecycleEvent::Failed, self.state.sim_time_s, &why, vec![])?;
                self.rec.record(COUPLER_LIFECYCLE.channel(), &sent)?;
                self.state.failure = Some(why);
            }
            Some(_) => {
                self.state.short_since.get_or_insert_with(Instant::now);
            }
            None => self.state.short_since = None,
        }
        Ok(())
    }

    /// A child that exited unsuccessfully. One that had said it finished
    /// and whose last messages never arrived (a stopped or frozen coupler:
    /// it gave up waiting for their acknowledgement) fails the run through
    /// [`Self::notice_missing_messages`] instead, which names them.
    fn notice_crashed_peer(&mut self) -> Result<()> {
        let mut lost = None;
        for p in self.peers.iter_mut() {
            if let Ok(Some(status)) = p.child.try_wait()
                && !status.success()
            {
                if missing_from_exited(&self.state, &[p.process], self.rec).is_some() {
                    continue;
                }
                lost = Some(format!("({status})"));
                self.lost_peer = Some(p.process);
                break;
            }
        }
        if let (Some(how), Some(who)) = (lost, self.lost_peer) {
            self.fail_for_lost(who, &how)?;
        }
        Ok(())
    }

    /// After the loop: the peers reaped, the run's outcome.
    fn end(mut self) -> Result<(ExitCode, RunState)> {
        reap(&mut self.peers);
        if self.stop.load(Ordering::Relaxed) {
            // the closing lines say where it stopped (`summarise`)
            return Ok((ExitCode::from(130), self.state));
        }
        if self.lost_peer == Some(Process::Micro) {
            // counted once every sample the dead peer left on the bus has
            // been taken
            let lacking = micro_lacking(&self.state, self.windows);
            if let Some(why) = self.state.failure.as_mut() {
                why.push_str(&lacking);
            }
        }
        outcome(self.state.failure.as_deref(), &self.rec.gaps)?;
        Ok((ExitCode::SUCCESS, self.state))
    }
}

/// A run that was not interrupted: an error when a side failed or when a
/// message was lost on the way (a sequence gap), whatever else went well.
pub(super) fn outcome(failure: Option<&str>, gaps: &[String]) -> Result<()> {
    if let Some(why) = failure {
        return Err(anyhow!("the run failed: {why}"));
    }
    if !gaps.is_empty() {
        return Err(anyhow!(
            "the recording has gaps (every message is kept, but some never arrived): {}",
            gaps.join("; ")
        ));
    }
    Ok(())
}

/// Stopped (or a peer missing) before the run began: whatever the peers
/// already published still goes into the recording.
fn abandon(
    peers: &mut [Peer],
    subs: &[RawSubscriber],
    rec: &mut Recorder,
    acks: &mut Acks,
    life: &mut LifecyclePublisher,
) -> Result<()> {
    interrupt(peers);
    let deadline = Instant::now() + SHUTDOWN_GRACE;
    loop {
        let worked = drain_into(subs, rec, acks, life)? > 0;
        let peers_done = peers
            .iter_mut()
            .all(|p| matches!(p.child.try_wait(), Ok(Some(_))));
        if (peers_done && !worked) || Instant::now() > deadline {
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    reap(peers);
    drain_into(subs, rec, acks, life)?;
    Ok(())
}
