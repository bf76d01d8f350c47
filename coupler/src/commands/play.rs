//! `coupler play`: publishes a recording back onto the bus, as its micro
//! side and coupler did live, so that an unchanged `macro-pbe run` consumes
//! it as if the run were live (rosbag2-style playback).
//!
//! The player opens the bus twice, as `micro-dpm` (the run description) and
//! as `coupler` (the kernel updates and the coupler's lifecycle), so that
//! the macro side finds the peers it expects. Messages go out at their
//! recorded simulation times scaled by `--rate`. `--start` seeks: the
//! updates before it go out at once (a PBE run cannot begin in the
//! middle, so the macro side integrates them as fast as it can) and the
//! pacing begins there; `--end` stops after the update ending there. On a
//! terminal the space key pauses and resumes. The macro side's PSD
//! snapshots are compared with the recorded ones.
//!
//! Only the macro side's inputs are played (`/micro/run`, `/coupler/kernel`):
//! there is no topic selection, and no loop (a PBE run cannot go back in
//! time; start another `macro-pbe run` and play again).

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use schemas::bus::{Bus, Publisher, Subscriber};
use schemas::lifecycle::LifecyclePublisher;
use schemas::messages::{
    KernelUpdate, Lifecycle, LifecycleEvent, PsdSnapshot, RunDescription, TopicCount,
};
use schemas::reader::Recording;
use schemas::topics::{COUPLER_LIFECYCLE, KERNEL, MACRO_LIFECYCLE, PSD, Process, RUN};

pub struct PlayArgs {
    pub recording: PathBuf,
    pub run_id: String,
    pub rate: f64,
    pub start_s: Option<f64>,
    pub end_s: Option<f64>,
    pub expect_identical: bool,
}

enum Item {
    Run(RunDescription),
    Kernel(KernelUpdate),
}

/// What `macro-pbe` needs of a recording, selected and in time order.
fn playlist(rec: &Recording, args: &PlayArgs) -> Result<Vec<(u64, Item)>> {
    if let Some(s) = args.start_s
        && !(s.is_finite() && s >= 0.0)
    {
        anyhow::bail!("--start {s}: give a sim time ≥ 0 s");
    }
    if let (Some(s), Some(e)) = (args.start_s, args.end_s)
        && s >= e
    {
        anyhow::bail!("--start {s} is not before --end {e}: give a start earlier than the end");
    }
    let mut items = Vec::new();
    for (h, m) in rec.messages(RUN)? {
        items.push((h.log_time_ns, Item::Run(m)));
    }
    for (h, m) in rec.messages(KERNEL)? {
        if args
            .end_s
            .is_none_or(|e| h.log_time_ns as f64 * 1e-9 <= e + 1e-12)
        {
            items.push((h.log_time_ns, Item::Kernel(m)));
        }
    }
    // stable: the run description first at equal times
    items.sort_by_key(|(t, i)| (*t, matches!(i, Item::Kernel(_))));
    Ok(items)
}

/// Raw, non-echoing stdin on a terminal; restores it when dropped.
struct RawTerminal(Option<libc::termios>);

impl RawTerminal {
    fn new() -> Self {
        if !std::io::stdin().is_terminal() {
            return RawTerminal(None);
        }
        // SAFETY: tcgetattr/tcsetattr on fd 0 with a zeroed, then filled, struct
        unsafe {
            let mut t: libc::termios = std::mem::zeroed();
            if libc::tcgetattr(0, &mut t) != 0 {
                return RawTerminal(None);
            }
            let saved = t;
            t.c_lflag &= !(libc::ICANON | libc::ECHO);
            t.c_cc[libc::VMIN] = 1;
            t.c_cc[libc::VTIME] = 0;
            libc::tcsetattr(0, libc::TCSANOW, &t);
            RawTerminal(Some(saved))
        }
    }
}

impl Drop for RawTerminal {
    fn drop(&mut self) {
        if let Some(saved) = self.0 {
            // SAFETY: restores the attributes read in `new`
            unsafe {
                libc::tcsetattr(0, libc::TCSANOW, &saved);
            }
        }
    }
}

/// The space key toggles `paused` (a reader thread on a terminal only).
fn watch_space(paused: Arc<AtomicBool>) -> RawTerminal {
    let raw = RawTerminal::new();
    if raw.0.is_some() {
        std::thread::spawn(move || {
            use std::io::Read;
            let mut b = [0u8; 1];
            while std::io::stdin().read(&mut b).is_ok_and(|n| n == 1) {
                if b[0] == b' ' {
                    let was = paused.fetch_xor(true, Ordering::Relaxed);
                    eprintln!(
                        "coupler: {}",
                        if was {
                            "playing"
                        } else {
                            "paused (space resumes)"
                        }
                    );
                }
            }
        });
    }
    raw
}

/// What the macro side has said so far.
#[derive(Default)]
struct MacroSide {
    received: Vec<PsdSnapshot>,
    failed: Option<String>,
    done: bool,
    lifecycle_seen: u64,
}

impl MacroSide {
    fn drain(&mut self, psd: &Subscriber<PsdSnapshot>, life: &Subscriber<Lifecycle>) -> Result<()> {
        while let Some(m) = psd.try_recv()? {
            self.received.push(m.message);
        }
        while let Some(m) = life.try_recv()? {
            self.lifecycle_seen += 1;
            match m.message.event {
                LifecycleEvent::Failed | LifecycleEvent::PeerLost => {
                    self.failed = Some(m.message.reason.clone())
                }
                LifecycleEvent::Finished => self.done = true,
                _ => {}
            }
        }
        Ok(())
    }
}

/// The player's seats on the bus: it speaks as the micro side (the run
/// description) and as the coupler (the kernel updates, its lifecycle),
/// and listens as the coupler to the macro side.
struct Stage {
    run_pub: Publisher<RunDescription>,
    kernel_pub: Publisher<KernelUpdate>,
    life: LifecyclePublisher,
    psd_sub: Subscriber<PsdSnapshot>,
    macro_life: Subscriber<Lifecycle>,
    /// The coupler's seat on /micro/run and the micro side's on the
    /// coupler's lifecycle, which the macro side expects to find taken.
    _echoes: (Subscriber<RunDescription>, Subscriber<Lifecycle>),
    /// The two nodes, dropped after their ports.
    _buses: (Bus, Bus),
}

impl Stage {
    fn open(run_id: &str, stop: &Arc<AtomicBool>) -> Result<Self> {
        let micro = Bus::new(Process::Micro, run_id, stop.clone())?;
        let coupler = Bus::new(Process::Coupler, run_id, stop.clone())?;
        Ok(Stage {
            run_pub: micro.publisher(RUN)?,
            kernel_pub: coupler.publisher(KERNEL)?,
            life: LifecyclePublisher::new(&coupler, schemas::VERSION)?,
            psd_sub: coupler.subscriber(PSD)?,
            macro_life: coupler.subscriber(MACRO_LIFECYCLE)?,
            _echoes: (
                coupler.subscriber(RUN)?,
                micro.subscriber(COUPLER_LIFECYCLE)?,
            ),
            _buses: (micro, coupler),
        })
    }

    /// Waits for the macro side on the three channels it reads (one
    /// deadline, each wait given up on its own error), then says started.
    fn wait_for_macro(&mut self, stop: &AtomicBool) -> Result<()> {
        let deadline = Instant::now() + schemas::bus::CONNECT_TIMEOUT;
        self.run_pub
            .wait_for_subscribers_by(stop, deadline, &mut || None)?;
        self.kernel_pub
            .wait_for_subscribers_by(stop, deadline, &mut || None)?;
        self.life
            .publisher()
            .wait_for_subscribers_by(stop, deadline, &mut || None)?;
        self.life.send(LifecycleEvent::Started, 0.0, "", vec![])?;
        Ok(())
    }

    fn send(&mut self, t_ns: u64, item: &Item) -> Result<()> {
        match item {
            Item::Run(m) => self.run_pub.send(t_ns, m)?,
            Item::Kernel(m) => self.kernel_pub.send(t_ns, m)?,
        };
        Ok(())
    }

    fn hear(&self, macro_side: &mut MacroSide) -> Result<()> {
        macro_side.drain(&self.psd_sub, &self.macro_life)
    }

    /// Says the coupler's last word (finished, or interrupted), lets the
    /// macro side answer the last update and say finished (30 s at most),
    /// and acknowledges what arrived, so that macro-pbe exits at once.
    fn finish(&mut self, macro_side: &mut MacroSide, interrupted: bool) -> Result<()> {
        let counts = vec![TopicCount {
            topic: KERNEL.name.into(),
            count: self.kernel_pub.published(),
        }];
        if interrupted {
            self.life
                .send(LifecycleEvent::Failed, 0.0, "interrupted (Ctrl-C)", counts)?;
        } else {
            self.life.send(LifecycleEvent::Finished, 0.0, "", counts)?;
        }
        let deadline = Instant::now() + Duration::from_secs(30);
        while !macro_side.done && macro_side.failed.is_none() && Instant::now() < deadline {
            self.hear(macro_side)?;
            std::thread::sleep(Duration::from_micros(500));
        }
        self.hear(macro_side)?;
        let _ = self.life.send(
            LifecycleEvent::Ack,
            0.0,
            Process::Macro.name(),
            vec![
                TopicCount {
                    topic: PSD.name.into(),
                    count: macro_side.received.len() as u64,
                },
                TopicCount {
                    topic: MACRO_LIFECYCLE.name.into(),
                    count: macro_side.lifecycle_seen,
                },
            ],
        );
        Ok(())
    }
}

/// The playback's clock: messages fall due at their recorded times from
/// `t_from`, scaled by the rate, and a pause moves every later one on.
struct Pacing {
    t_from_ns: u64,
    rate: f64,
    clock: Instant,
    paused_for: Duration,
}

impl Pacing {
    /// Waits until the message of `t_ns` is due, hearing the macro side
    /// meanwhile and holding while paused; false when stopped.
    fn wait_for(
        &mut self,
        t_ns: u64,
        stage: &Stage,
        macro_side: &mut MacroSide,
        paused: &AtomicBool,
        stop: &AtomicBool,
        bar: &indicatif::ProgressBar,
    ) -> Result<bool> {
        let due =
            Duration::from_secs_f64(t_ns.saturating_sub(self.t_from_ns) as f64 * 1e-9 / self.rate);
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(false);
            }
            stage.hear(macro_side)?;
            if let Some(why) = &macro_side.failed {
                bail!("macro-pbe failed while playing: {why}");
            }
            if paused.load(Ordering::Relaxed) {
                bar.set_message("paused (space: go on)");
                let pause_began = Instant::now();
                while paused.load(Ordering::Relaxed) && !stop.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(20));
                }
                self.paused_for += pause_began.elapsed();
                continue;
            }
            let now = self.clock.elapsed();
            if now >= due + self.paused_for {
                return Ok(true);
            }
            std::thread::sleep((due + self.paused_for - now).min(Duration::from_millis(5)));
        }
    }
}

/// The largest difference of any class number between the macro side's
/// snapshots and the recorded ones of the same window (infinite where the
/// grids differ), and how many windows were compared.
fn largest_difference(received: &[PsdSnapshot], recorded: &[PsdSnapshot]) -> (f64, usize) {
    let (mut max_abs, mut compared) = (0.0f64, 0usize);
    for s in received {
        if let Some(r) = recorded.iter().find(|r| r.window == s.window) {
            compared += 1;
            for (a, b) in r.numbers.iter().zip(&s.numbers) {
                max_abs = max_abs.max((a - b).abs());
            }
            if r.numbers.len() != s.numbers.len() {
                max_abs = f64::INFINITY;
            }
        }
    }
    (max_abs, compared)
}

pub fn play(args: PlayArgs, stop: Arc<AtomicBool>) -> Result<ExitCode> {
    if !(args.rate.is_finite() && args.rate > 0.0) {
        bail!("--rate {}: must be a number > 0", args.rate);
    }
    let rec = Recording::open(&args.recording)?;
    let items = playlist(&rec, &args)?;
    if items.is_empty() {
        bail!(
            "{}: nothing to play (no /micro/run or /coupler/kernel message up to --end)",
            args.recording.display()
        );
    }
    let recorded: Vec<PsdSnapshot> = rec.payloads(PSD)?;
    let mut stage = Stage::open(&args.run_id, &stop)?;
    eprintln!(
        "coupler: playing {} on run id {} at {}× (start `macro-pbe run <scene> --run-id {}`)",
        args.recording.display(),
        args.run_id,
        args.rate,
        args.run_id
    );
    stage.wait_for_macro(&stop)?;

    let paused = Arc::new(AtomicBool::new(false));
    let _terminal = watch_space(paused.clone());
    let mut macro_side = MacroSide::default();
    let started = Instant::now();
    // pacing from --start (the seek) or from the first message
    let t_from_ns = args
        .start_s
        .map_or(items[0].0, |s| schemas::sim_time_ns(s).max(items[0].0));
    let seeking = items
        .iter()
        .filter(|(t, i)| *t < t_from_ns && matches!(i, Item::Kernel(_)))
        .count();
    if seeking > 0 {
        eprintln!(
            "coupler: seeking: the {seeking} kernel updates before {} s go out at once",
            t_from_ns as f64 * 1e-9
        );
    }
    let mut pacing = Pacing {
        t_from_ns,
        rate: args.rate,
        clock: Instant::now(),
        paused_for: Duration::ZERO,
    };
    let mut sent = 0u64;
    // the position, on a terminal
    let bar = position_bar(items.last().map_or(0, |(t, _)| *t));
    for (t_ns, item) in &items {
        if !pacing.wait_for(*t_ns, &stage, &mut macro_side, &paused, &stop, &bar)? {
            break;
        }
        stage.send(*t_ns, item)?;
        sent += 1;
        bar.set_position(*t_ns / 1_000_000);
        bar.set_message(format!(
            "t = {:.2} s, {} snapshots back (space: pause)",
            *t_ns as f64 * 1e-9,
            macro_side.received.len()
        ));
    }
    bar.finish_and_clear();
    let interrupted = stop.load(Ordering::Relaxed);
    stage.finish(&mut macro_side, interrupted)?;
    if interrupted {
        eprintln!("coupler: playback interrupted after {sent} messages");
        return Ok(ExitCode::from(130));
    }
    if let Some(why) = macro_side.failed {
        bail!("macro-pbe failed: {why}");
    }

    let (max_abs, compared) = largest_difference(&macro_side.received, &recorded);
    println!(
        "played {sent} messages of {} in {:.3} s at {}×; macro-pbe answered {} snapshots ({compared} compared with the recording): max_abs_diff = {max_abs:e}",
        args.recording.display(),
        started.elapsed().as_secs_f64(),
        args.rate,
        macro_side.received.len(),
    );
    if args.expect_identical && (compared == 0 || max_abs != 0.0 || !macro_side.done) {
        bail!(
            "the played run differs from the recording (max_abs_diff = {max_abs:e}, {compared} snapshots compared, macro-pbe finished: {})",
            macro_side.done
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// A bar of the playback's simulated time (ms) on stderr, hidden when
/// stderr is not a terminal.
fn position_bar(end_ns: u64) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    let target = if std::io::stderr().is_terminal() {
        indicatif::ProgressDrawTarget::stderr()
    } else {
        indicatif::ProgressDrawTarget::hidden()
    };
    let bar = indicatif::ProgressBar::with_draw_target(Some(end_ns / 1_000_000), target);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:20} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}
