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
use schemas::bus::Bus;
use schemas::lifecycle::LifecyclePublisher;
use schemas::messages::{KernelUpdate, LifecycleEvent, PsdSnapshot, RunDescription, TopicCount};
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
    fn drain(
        &mut self,
        psd: &schemas::bus::Subscriber<PsdSnapshot>,
        life: &schemas::bus::Subscriber<schemas::messages::Lifecycle>,
    ) -> Result<()> {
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

    let micro = Bus::new(Process::Micro, &args.run_id, stop.clone())?;
    let coupler = Bus::new(Process::Coupler, &args.run_id, stop.clone())?;
    let mut run_pub = micro.publisher(RUN)?;
    let _run_echo = coupler.subscriber(RUN)?; // the coupler's seat on /micro/run
    let mut kernel_pub = coupler.publisher(KERNEL)?;
    let mut life = LifecyclePublisher::new(&coupler, schemas::VERSION)?;
    let _life_echo = micro.subscriber(COUPLER_LIFECYCLE)?; // the micro side's seat
    let psd_sub = coupler.subscriber(PSD)?;
    let macro_life = coupler.subscriber(MACRO_LIFECYCLE)?;
    eprintln!(
        "coupler: playing {} on run id {} at {}× (start `macro-pbe run <scene> --run-id {}`)",
        args.recording.display(),
        args.run_id,
        args.rate,
        args.run_id
    );
    // one deadline for the three waits, each given up on its own error
    let deadline = std::time::Instant::now() + schemas::bus::CONNECT_TIMEOUT;
    run_pub.wait_for_subscribers_by(&stop, deadline, &mut || None)?;
    kernel_pub.wait_for_subscribers_by(&stop, deadline, &mut || None)?;
    life.publisher()
        .wait_for_subscribers_by(&stop, deadline, &mut || None)?;
    life.send(LifecycleEvent::Started, 0.0, "", vec![])?;

    let paused = Arc::new(AtomicBool::new(false));
    let _terminal = watch_space(paused.clone());
    let mut macro_side = MacroSide::default();
    let started = Instant::now();
    // pacing from --start (the seek) or from the first message
    let t_from = args
        .start_s
        .map_or(items[0].0, |s| schemas::sim_time_ns(s).max(items[0].0));
    let seeking = items
        .iter()
        .filter(|(t, i)| *t < t_from && matches!(i, Item::Kernel(_)))
        .count();
    if seeking > 0 {
        eprintln!(
            "coupler: seeking: the {seeking} kernel updates before {} s go out at once",
            t_from as f64 * 1e-9
        );
    }
    let mut sent = 0u64;
    let clock = Instant::now();
    let mut offset = Duration::ZERO;
    // the position, on a terminal
    let end_ns = items.last().map_or(0, |(t, _)| *t);
    let bar = position_bar(end_ns);
    'play: for (t_ns, item) in &items {
        let due = Duration::from_secs_f64(t_ns.saturating_sub(t_from) as f64 * 1e-9 / args.rate);
        loop {
            if stop.load(Ordering::Relaxed) {
                break 'play;
            }
            macro_side.drain(&psd_sub, &macro_life)?;
            if let Some(why) = &macro_side.failed {
                bail!("macro-pbe failed while playing: {why}");
            }
            if paused.load(Ordering::Relaxed) {
                bar.set_message("paused (space: go on)");
                let pause_began = Instant::now();
                while paused.load(Ordering::Relaxed) && !stop.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(20));
                }
                offset += pause_began.elapsed();
                continue;
            }
            let now = clock.elapsed();
            if now >= due + offset {
                break;
            }
            std::thread::sleep((due + offset - now).min(Duration::from_millis(5)));
        }
        match item {
            Item::Run(m) => {
                run_pub.send(*t_ns, m)?;
            }
            Item::Kernel(m) => {
                kernel_pub.send(*t_ns, m)?;
            }
        }
        sent += 1;
        bar.set_position(*t_ns / 1_000_000);
        bar.set_message(format!(
            "t = {:.2} s, {} snapshots back (space: pause)",
            *t_ns as f64 * 1e-9,
            macro_side.received.len()
        ));
    }
    bar.finish_and_clear();
    let counts = vec![TopicCount {
        topic: KERNEL.name.into(),
        count: kernel_pub.published(),
    }];
    let interrupted = stop.load(Ordering::Relaxed);
    if interrupted {
        life.send(LifecycleEvent::Failed, 0.0, "interrupted (Ctrl-C)", counts)?;
    } else {
        life.send(LifecycleEvent::Finished, 0.0, "", counts)?;
    }
    // the macro side answers the last update, then says finished
    let deadline = Instant::now() + Duration::from_secs(30);
    while !macro_side.done && macro_side.failed.is_none() && Instant::now() < deadline {
        macro_side.drain(&psd_sub, &macro_life)?;
        std::thread::sleep(Duration::from_micros(500));
    }
    macro_side.drain(&psd_sub, &macro_life)?;
    // acknowledge what arrived, so that macro-pbe exits at once
    let _ = life.send(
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
    if interrupted {
        eprintln!("coupler: playback interrupted after {sent} messages");
        return Ok(ExitCode::from(130));
    }
    if let Some(why) = macro_side.failed {
        bail!("macro-pbe failed: {why}");
    }

    let (mut max_abs, mut compared) = (0.0f64, 0usize);
    for s in &macro_side.received {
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
