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
use schemas::scene::SceneSource;
use schemas::topics::{COUPLER_LIFECYCLE, KERNEL, PSD, Process, RUN};

use macro_pbe::kernels::Shape;
use macro_pbe::solver::{PbeSolver, SolverConfig, SolverState};
use schemas::checkpoint::Checkpointer;
use schemas::scene::{GridChoice, IntegratorChoice, MacroSpec, PbeMethod};

#[derive(Parser)]
#[command(
    name = "macro-pbe",
    version = schemas::VERSION,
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
        /// Run id (service-name prefix) of the coupler to join: the one
        /// `coupler live --manual` or `coupler play` prints.
        #[arg(long)]
        run_id: String,
        /// Write checkpoints into DIR (`time.checkpoint_every_s` apart).
        #[arg(long, value_name = "DIR")]
        checkpoints: Option<PathBuf>,
        /// Resume from a checkpoint: a boundary folder (`…/checkpoints/w000012`),
        /// or a checkpoints or run folder (its latest complete boundary).
        #[arg(long, value_name = "PATH")]
        resume: Option<PathBuf>,
    },
    /// Run the solver alone on a recording's kernel updates and compare with
    /// its recorded snapshots.
    Replay {
        /// A recording written by `coupler live`.
        recording: PathBuf,
        /// Fail (exit 1) unless every snapshot is reproduced bit for bit.
        #[arg(long)]
        expect_identical: bool,
        /// Replay with another method than the recorded scene's.
        #[arg(long, value_parser = parse_method)]
        method: Option<PbeMethod>,
        /// Another grid: uniform or geometric.
        #[arg(long, value_parser = parse_grid)]
        grid: Option<GridChoice>,
        /// Another number of cells.
        #[arg(long)]
        cells: Option<u32>,
        /// Another pivot ratio (geometric grid).
        #[arg(long)]
        ratio: Option<f64>,
        /// Another integrator: tsit45, bdf or auto.
        #[arg(long, value_parser = parse_integrator)]
        integrator: Option<IntegratorChoice>,
        /// Another relative tolerance of the integrator (the scene's `macro.rtol` otherwise).
        #[arg(long, allow_negative_numbers = true)]
        rtol: Option<f64>,
        /// Another absolute tolerance of the integrator (the scene's `macro.atol` otherwise).
        #[arg(long, allow_negative_numbers = true)]
        atol: Option<f64>,
    },
    /// Work-precision study: methods × grids × tolerances for the constant,
    /// sum and shear kernels, one JSON object per run, and a chart.
    Bench {
        /// JSON lines only (no message about the chart).
        #[arg(long)]
        json: bool,
        /// Where the chart goes.
        #[arg(long, default_value = "runs/bench")]
        out: PathBuf,
        /// Draw the chart again from a study's JSON lines (a saved
        /// `bench --json` output) instead of running it.
        #[arg(long, value_name = "JSONL")]
        chart_from: Option<PathBuf>,
    },
}

fn parse_enum<T: serde::de::DeserializeOwned>(
    s: &str,
    what: &str,
    names: &str,
) -> Result<T, String> {
    serde::Deserialize::deserialize(
        serde::de::value::StrDeserializer::<serde::de::value::Error>::new(s),
    )
    .map_err(|_| format!("unknown {what} {s:?}; use one of {names}"))
}
fn parse_method(s: &str) -> Result<PbeMethod, String> {
    parse_enum(s, "method", "exact-discrete, cell-average, fixed-pivot")
}
fn parse_grid(s: &str) -> Result<GridChoice, String> {
    parse_enum(s, "grid", "uniform, geometric")
}
fn parse_integrator(s: &str) -> Result<IntegratorChoice, String> {
    parse_enum(s, "integrator", "tsit45, bdf, auto")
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
            let ckpt = Checkpointer::open(Process::Macro, checkpoints, resume, &scene.text)?;
            schemas::signals::unless_interrupted(live(&scene, &run_id, ckpt, stop.clone()), &stop)
        }
        Command::Bench {
            chart_from: Some(jsonl),
            out,
            ..
        } => {
            crate::bench::redraw(&jsonl, &out)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Bench { json, out, .. } => {
            crate::bench::bench(json, &out)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Replay {
            recording,
            expect_identical,
            method,
            grid,
            cells,
            ratio,
            integrator,
            rtol,
            atol,
        } => {
            let overrides = move |spec: &mut MacroSpec| {
                if let Some(m) = method {
                    spec.method = m;
                }
                if let Some(g) = grid {
                    spec.grid = g;
                }
                if let Some(c) = cells {
                    spec.cells = c;
                }
                if let Some(r) = ratio {
                    spec.ratio = r;
                }
                if let Some(i) = integrator {
                    spec.integrator = i;
                }
                if let Some(r) = rtol {
                    spec.rtol = r;
                }
                if let Some(a) = atol {
                    spec.atol = a;
                }
            };
            replay(&recording, expect_identical, overrides)
        }
    }
}

/// What macro-pbe's checkpoint holds: the run's description (a resumed
/// run is not sent it again) and the solver.
#[derive(serde::Serialize, serde::Deserialize)]
struct MacroState {
    run: RunDescription,
    solver: SolverState,
}

/// The solver configuration for a run, from the `[macro]` settings.
fn config_for(spec: &MacroSpec, run: &RunDescription) -> SolverConfig {
    let classes = run
        .initial
        .iter()
        .map(|c| c.class as usize)
        .max()
        .unwrap_or(1);
    SolverConfig::from_spec(spec, classes)
}

/// The solver for a run, from the `[macro]` settings and the run's start.
fn solver_for(spec: &MacroSpec, run: &RunDescription) -> Result<PbeSolver> {
    let config = config_for(spec, run);
    Ok(PbeSolver::new(
        config,
        Shape::Shear,
        run.v0_m3,
        run.statistics_from_s,
        &run.initial,
    )?)
}

fn live(
    source: &SceneSource,
    run_id: &str,
    mut ckpt: Checkpointer<MacroState>,
    stop: Arc<AtomicBool>,
) -> Result<ExitCode> {
    let scene = &source.scene;
    // a long solve stops at its next step on Ctrl-C
    macro_pbe::integrate::interrupt_on(stop.clone());
    let bus = Bus::new(Process::Macro, run_id, stop.clone())?;
    let run_sub = bus.subscriber(RUN)?;
    let kernel_sub = bus.subscriber(KERNEL)?;
    let coupler_life = bus.subscriber(COUPLER_LIFECYCLE)?;
    let mut life = LifecyclePublisher::new(&bus, schemas::VERSION)?.for_scene(&source.text);
    let mut psd_pub = bus.publisher(PSD)?;
    let by_hand = schemas::lifecycle::started_by_hand();
    if by_hand {
        eprintln!(
            "macro-pbe: scene {} (run id {run_id}): waiting for the coupler (`coupler live SCENE --run-id {run_id} --attach`)",
            scene.scene.name
        );
    }
    let wall = std::time::Instant::now();
    // one deadline for both waits
    let deadline = std::time::Instant::now() + schemas::bus::CONNECT_TIMEOUT;
    life.publisher()
        .wait_for_subscribers_by(&stop, deadline, &mut || None)?;
    psd_pub.wait_for_subscribers_by(&stop, deadline, &mut || None)?;
    let counts = |p: &schemas::bus::Publisher<_>| {
        vec![TopicCount {
            topic: p.topic().into(),
            count: p.published(),
        }]
    };

    let mut solver: Option<PbeSolver> = None;
    let mut run: Option<RunDescription> = None;
    // the number of windows of the run, from its description
    let mut windows: Option<u64> = None;
    // Some(n): the coupler finished after publishing n kernel updates
    let mut coupler_done: Option<u64> = None;
    let mut updates = 0u64;
    // a resumed run starts from the checkpoint's solver, its channels
    // going on where the checkpoint left them
    let mut started = String::new();
    if let Some(schemas::checkpoint::Checkpoint { header, state }) = ckpt.resumed.take() {
        psd_pub.resume_at(header.published_on(PSD.name));
        life.resume_at(header.published_on(life.publisher().topic()));
        let config = config_for(&scene.macro_solver, &state.run);
        solver = Some(PbeSolver::from_state(
            config,
            Shape::Shear,
            state.run.v0_m3,
            state.solver,
        )?);
        windows = Some(state.run.windows as u64);
        updates = u64::from(header.windows_done);
        run = Some(state.run);
        started = format!(
            "resumed from checkpoint {}",
            ckpt.resumed_from.as_deref().unwrap_or("?")
        );
    }
    let t0 = solver.as_ref().map_or(0.0, |s| s.time_s());
    life.send(LifecycleEvent::Started, t0, &started, vec![])?;
    let published = |life: &LifecyclePublisher, psd_pub: &schemas::bus::Publisher<_>| {
        let mut c = counts(psd_pub);
        c.push(TopicCount {
            topic: life.publisher().topic().into(),
            count: life.publisher().published(),
        });
        c
    };
    let mut last_check = std::time::Instant::now();
    'run: loop {
        if let Some(dead) = bus.lost_peer_every(&[Process::Coupler], &mut last_check) {
            let t = solver.as_ref().map_or(0.0, |s| s.time_s());
            let why = format!(
                "{} died (its iceoryx2 node is {}: killed?)",
                dead.0.name(),
                dead.1
            );
            let _ = life.send(LifecycleEvent::PeerLost, t, &why, counts(&psd_pub));
            bail!("{why}; stopping at t = {t} s");
        }
        if stop.load(Ordering::Relaxed) {
            let t = solver.as_ref().map_or(0.0, |s| s.time_s());
            let last = life.send(
                LifecycleEvent::Failed,
                t,
                "interrupted (Ctrl-C)",
                counts(&psd_pub),
            )?;
            schemas::lifecycle::await_ack(&coupler_life, Process::Macro, &last);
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
                    let last = life.send(LifecycleEvent::Failed, t, &why, counts(&psd_pub))?;
                    schemas::lifecycle::await_ack(&coupler_life, Process::Macro, &last);
                    bail!(why);
                }
                _ => {}
            }
        }
        if solver.is_none()
            && let Some(r) = run_sub.try_recv()?
        {
            let s = solver_for(&scene.macro_solver, &r.message)?;
            windows = Some(r.message.windows as u64);
            // the boundary before the first window, which a checkpoint
            // of the micro side's warm-up needs
            if !scene.warm_up_checkpoints_s().is_empty() {
                let state = MacroState {
                    run: r.message.clone(),
                    solver: s.state(),
                };
                ckpt.write(0, s.time_s(), published(&life, &psd_pub), &state);
            }
            solver = Some(s);
            run = Some(r.message);
        }
        let mut worked = false;
        if let Some(s) = solver.as_mut() {
            while let Some(u) = kernel_sub.try_recv()? {
                let snap = match s.advance(&u.message) {
                    Ok(snap) => snap,
                    // a solve cut short by Ctrl-C: said as an interruption above
                    Err(_) if stop.load(Ordering::Relaxed) => continue 'run,
                    Err(e) => {
                        let last = life.send(
                            LifecycleEvent::Failed,
                            s.time_s(),
                            &e.to_string(),
                            counts(&psd_pub),
                        )?;
                        schemas::lifecycle::await_ack(&coupler_life, Process::Macro, &last);
                        return Err(e.into());
                    }
                };
                psd_pub.send(u.header.log_time_ns, &snap)?;
                updates += 1;
                worked = true;
                if scene.checkpoint_after_window(u.message.window)
                    && let Some(r) = &run
                {
                    let state = MacroState {
                        run: r.clone(),
                        solver: s.state(),
                    };
                    ckpt.write(
                        updates as u32,
                        s.time_s(),
                        published(&life, &psd_pub),
                        &state,
                    );
                }
            }
        }
        // every window answered: done (the coupler speaks last)
        if windows == Some(updates) {
            break;
        }
        if let Some(sent) = coupler_done
            && !worked
        {
            if updates != sent {
                let why = format!("the coupler sent {sent} kernel updates but {updates} arrived");
                let last = life.send(LifecycleEvent::Failed, 0.0, &why, counts(&psd_pub))?;
                schemas::lifecycle::await_ack(&coupler_life, Process::Macro, &last);
                bail!(why);
            }
            break;
        }
        if !worked {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
    let t = solver.as_ref().map_or(0.0, |s| s.time_s());
    let last = life.send(LifecycleEvent::Finished, t, "", counts(&psd_pub))?;
    // finished, but with no acknowledgement the recording may lack the
    // last messages (said on stderr): not a success
    if !schemas::lifecycle::await_ack(&coupler_life, Process::Macro, &last) {
        return Ok(ExitCode::from(1));
    }
    if by_hand {
        eprintln!(
            "macro-pbe: finished: {updates} kernel updates to t = {t} s ({}) in {:.1} s",
            solver
                .as_ref()
                .map_or_else(|| "no solver".to_owned(), |s| s.config_label()),
            wall.elapsed().as_secs_f64()
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn replay(
    path: &Path,
    expect_identical: bool,
    overrides: impl Fn(&mut MacroSpec),
) -> Result<ExitCode> {
    let rec = Recording::open(path)?;
    let scene = rec.scene().with_context(|| {
        format!(
            "{}: no scene.toml attachment; was it written by `coupler live`?",
            path.display()
        )
    })??;
    let run = rec
        .messages(RUN)?
        .into_iter()
        .next()
        .with_context(|| format!("{}: no message on {}", path.display(), RUN.name))?
        .1;
    let recorded = rec.messages(PSD)?;
    let mut spec = scene.macro_solver.clone();
    overrides(&mut spec);
    let classes = run
        .initial
        .iter()
        .map(|c| c.class as usize)
        .max()
        .unwrap_or(1);
    spec.validate(classes)
        .map_err(|e| anyhow::anyhow!("replay options: {e}"))?;
    let same_grid = spec.grid == scene.macro_solver.grid
        && spec.cells_for(classes) == scene.macro_solver.cells_for(classes)
        && (spec.grid == GridChoice::Uniform || spec.ratio == scene.macro_solver.ratio);
    let mut solver = solver_for(&spec, &run)?;
    let mut max_moment = [0.0f64; 3];
    let mut max_abs = 0.0f64;
    let mut max_rel = 0.0f64;
    let mut compared = 0usize;
    let started = std::time::Instant::now();
    for (_, update) in rec.messages(KERNEL)? {
        let snap = solver.advance(&update)?;
        if let Some((_, live)) = recorded.iter().find(|(_, s)| s.window == snap.window) {
            for (m, (a, b)) in max_moment.iter_mut().zip([
                (live.mu0, snap.mu0),
                (live.mu1_m3, snap.mu1_m3),
                (live.mu2_m6, snap.mu2_m6),
            ]) {
                if a != b {
                    *m = m.max((a - b).abs() / a.abs().max(b.abs()));
                }
            }
            compared += 1;
            if !same_grid {
                continue;
            }
            for (a, b) in live.numbers.iter().zip(&snap.numbers) {
                let d = (a - b).abs();
                max_abs = max_abs.max(d);
                if d > 0.0 {
                    max_rel = max_rel.max(d / a.abs().max(b.abs()));
                }
            }
        }
    }
    let numbers = if same_grid {
        format!("max_abs_diff = {max_abs:e}, max_rel_diff = {max_rel:e}")
    } else {
        "class numbers not compared (another grid)".to_owned()
    };
    println!(
        "replayed {} ({} snapshots compared) in {:.3} s with {}: largest difference from the live run: {numbers}",
        path.display(),
        compared,
        started.elapsed().as_secs_f64(),
        spec.method.name(),
    );
    println!(
        "largest relative difference of the moments: mu0 {:e}, mu1 {:e}, mu2 {:e}{}",
        max_moment[0],
        max_moment[1],
        max_moment[2],
        if same_grid {
            ""
        } else {
            " (other grid: class numbers not compared)"
        }
    );
    if compared == 0 {
        bail!(
            "{}: no recorded snapshot matched a replayed window",
            path.display()
        );
    }
    if expect_identical && (max_abs != 0.0 || !same_grid || max_moment.iter().any(|&m| m != 0.0)) {
        eprintln!("macro-pbe: replay differs from the live run (expected identical)");
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

schemas::every_argument_has_help!(Cli);
