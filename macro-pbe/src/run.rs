//! `macro-pbe run` (live, on the bus) and `macro-pbe replay` (from a recording).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use schemas::bus::Bus;
use schemas::lifecycle::LifecyclePublisher;
use schemas::messages::{LifecycleEvent, RunDescription, TopicCount};
use schemas::reader::Recording;
use schemas::scene::{Scene, SceneSource};
use schemas::topics::{COUPLER_LIFECYCLE, KERNEL, PSD, Process, RUN};

use macro_pbe::solver::{PbeSolver, Tolerances};

#[derive(Parser)]
#[command(
    name = "macro-pbe",
    version,
    about = "Macro side: population balance for aggregation with the fed kernel"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Solve live: take kernel updates from the bus of RUN_ID, publish PSD snapshots.
    Run {
        /// Scene file (TOML); the embedded quickstart when omitted.
        scene: Option<PathBuf>,
        #[arg(long)]
        run_id: String,
    },
    /// Run the solver alone on a recording's kernel updates and compare with
    /// its recorded snapshots.
    Replay {
        /// A recording written by `coupler live`.
        recording: PathBuf,
        /// Fail (exit 1) unless every snapshot is reproduced bit for bit.
        #[arg(long)]
        expect_identical: bool,
    },
}

pub fn main() -> Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Run { scene, run_id } => {
            let scene = SceneSource::load(scene.as_deref())?;
            let stop = Arc::new(AtomicBool::new(false));
            let flag = stop.clone();
            ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst))
                .context("installing the Ctrl-C handler")?;
            live(&scene.scene, &run_id, stop)
        }
        Command::Replay {
            recording,
            expect_identical,
        } => replay(&recording, expect_identical),
    }
}

/// The solver for a run, from the scene's settings and the run's start.
fn solver_for(scene: &Scene, run: &RunDescription) -> Result<PbeSolver> {
    let tol = Tolerances {
        rtol: scene.macro_solver.rtol,
        atol: scene.macro_solver.atol,
    };
    Ok(PbeSolver::new(
        scene.macro_classes(),
        run.v0_m3,
        tol,
        run.statistics_from_s,
        &run.initial,
    )?)
}

fn live(scene: &Scene, run_id: &str, stop: Arc<AtomicBool>) -> Result<ExitCode> {
    let bus = Bus::new(Process::Macro, run_id, stop.clone())?;
    let run_sub = bus.subscriber(RUN)?;
    let kernel_sub = bus.subscriber(KERNEL)?;
    let coupler_life = bus.subscriber(COUPLER_LIFECYCLE)?;
    let mut life = LifecyclePublisher::new(&bus, env!("CARGO_PKG_VERSION"))?;
    let mut psd_pub = bus.publisher(PSD)?;
    life.publisher().wait_for_subscribers(&stop)?;
    psd_pub.wait_for_subscribers(&stop)?;
    life.send(LifecycleEvent::Started, 0.0, "", vec![])?;
    let counts = |p: &schemas::bus::Publisher<_>| {
        vec![TopicCount {
            topic: p.topic().into(),
            count: p.published(),
        }]
    };

    let mut solver: Option<PbeSolver> = None;
    // Some(n): the coupler finished after publishing n kernel updates
    let mut coupler_done: Option<u64> = None;
    let mut updates = 0u64;
    loop {
        if stop.load(Ordering::Relaxed) {
            let t = solver.as_ref().map_or(0.0, |s| s.time_s());
            life.send(
                LifecycleEvent::Failed,
                t,
                "interrupted (Ctrl-C)",
                counts(&psd_pub),
            )?;
            return Ok(ExitCode::from(130));
        }
        // lifecycle first: every update sent before the coupler's last word is then already queued
        while let Some(m) = coupler_life.try_recv()? {
            match m.message.event {
                LifecycleEvent::Finished => {
                    let sent = m.message.published.iter().find(|c| c.topic == KERNEL.name);
                    coupler_done = Some(sent.map_or(0, |c| c.count));
                }
                LifecycleEvent::Failed => {
                    let why = format!("the coupler failed: {}", m.message.reason);
                    let t = solver.as_ref().map_or(0.0, |s| s.time_s());
                    life.send(LifecycleEvent::Failed, t, &why, counts(&psd_pub))?;
                    bail!(why);
                }
                _ => {}
            }
        }
        if solver.is_none()
            && let Some(r) = run_sub.try_recv()?
        {
            solver = Some(solver_for(scene, &r.message)?);
        }
        let mut worked = false;
        if let Some(s) = solver.as_mut() {
            while let Some(u) = kernel_sub.try_recv()? {
                let snap = match s.advance(&u.message) {
                    Ok(snap) => snap,
                    Err(e) => {
                        life.send(
                            LifecycleEvent::Failed,
                            s.time_s(),
                            &e.to_string(),
                            counts(&psd_pub),
                        )?;
                        return Err(e.into());
                    }
                };
                psd_pub.send(u.header.log_time_ns, &snap)?;
                updates += 1;
                worked = true;
            }
        }
        if let Some(sent) = coupler_done
            && !worked
        {
            if updates != sent {
                let why = format!("the coupler sent {sent} kernel updates but {updates} arrived");
                life.send(LifecycleEvent::Failed, 0.0, &why, counts(&psd_pub))?;
                bail!(why);
            }
            break;
        }
        if !worked {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
    let t = solver.as_ref().map_or(0.0, |s| s.time_s());
    life.send(LifecycleEvent::Finished, t, "", counts(&psd_pub))?;
    Ok(ExitCode::SUCCESS)
}

fn replay(path: &Path, expect_identical: bool) -> Result<ExitCode> {
    let rec = Recording::open(path)?;
    let scene_text = rec.attachments.get("scene.toml").with_context(|| {
        format!(
            "{}: no scene.toml attachment; was it written by `coupler live`?",
            path.display()
        )
    })?;
    let scene_text =
        std::str::from_utf8(scene_text).context("the scene attachment is not UTF-8")?;
    let scene = Scene::from_toml(
        &format!("{} (attached scene.toml)", path.display()),
        scene_text,
    )?;
    let run = rec
        .messages(RUN)?
        .into_iter()
        .next()
        .with_context(|| format!("{}: no message on {}", path.display(), RUN.name))?
        .1;
    let recorded = rec.messages(PSD)?;
    let mut solver = solver_for(&scene, &run)?;
    let mut max_abs = 0.0f64;
    let mut max_rel = 0.0f64;
    let mut compared = 0usize;
    let started = std::time::Instant::now();
    for (_, update) in rec.messages(KERNEL)? {
        let snap = solver.advance(&update)?;
        if let Some((_, live)) = recorded.iter().find(|(_, s)| s.window == snap.window) {
            if live.numbers.len() != snap.numbers.len() {
                bail!(
                    "window {}: the recording has {} classes, this solver {}",
                    snap.window,
                    live.numbers.len(),
                    snap.numbers.len()
                );
            }
            for (a, b) in live.numbers.iter().zip(&snap.numbers) {
                let d = (a - b).abs();
                max_abs = max_abs.max(d);
                if d > 0.0 {
                    max_rel = max_rel.max(d / a.abs().max(b.abs()));
                }
            }
            compared += 1;
        }
    }
    println!(
        "replayed {} ({} snapshots compared) in {:.3} s: largest difference from the live run: max_abs_diff = {:e}, max_rel_diff = {:e}",
        path.display(),
        compared,
        started.elapsed().as_secs_f64(),
        max_abs,
        max_rel
    );
    if compared == 0 {
        bail!(
            "{}: no recorded snapshot matched a replayed window",
            path.display()
        );
    }
    if expect_identical && max_abs != 0.0 {
        eprintln!("macro-pbe: replay differs from the live run (expected identical)");
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}
