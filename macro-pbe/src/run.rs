//! macro-pbe's commands: `run` (live, on the bus: [`crate::live`]),
//! `replay` (from a recording) and `bench`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use schemas::checkpoint::Checkpointer;
use schemas::reader::Recording;
use schemas::scene::SceneSource;
use schemas::scene::{GridChoice, IntegratorChoice, MacroSpec, PbeMethod};
use schemas::topics::{KERNEL, PSD, Process, RUN};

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
        /// `coupler live --attach` or `coupler play` prints.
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
            schemas::signals::unless_interrupted(
                crate::live::live(&scene, &run_id, ckpt, stop.clone()),
                &stop,
            )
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
    let classes = macro_pbe::solver::classes(&run);
    spec.validate(classes)
        .map_err(|e| anyhow::anyhow!("replay options: {e}"))?;
    let same_grid = spec.grid == scene.macro_solver.grid
        && spec.cells_for(classes) == scene.macro_solver.cells_for(classes)
        && (spec.grid == GridChoice::Uniform || spec.ratio == scene.macro_solver.ratio);
    let mut solver = macro_pbe::solver::solver_for(&spec, &run)?;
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
            if live.numbers.len() != snap.numbers.len() {
                // cells the other run lacks differ by all they hold
                max_abs = f64::INFINITY;
                max_rel = 1.0;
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
        format!(
            "max_abs_diff = {}, max_rel_diff = {}",
            sci(max_abs),
            sci(max_rel)
        )
    } else {
        "class numbers not compared (another grid)".to_owned()
    };
    println!(
        "replayed {} ({} snapshots compared) in {:.3} s with {}: largest difference from the live run: {numbers}",
        schemas::terminal::shown_path(path),
        compared,
        started.elapsed().as_secs_f64(),
        spec.method.name(),
    );
    println!(
        "largest relative difference of the moments: mu0 {}, mu1 {}, mu2 {}{}",
        sci(max_moment[0]),
        sci(max_moment[1]),
        sci(max_moment[2]),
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
    if expect_identical && compared != recorded.len() {
        eprintln!(
            "macro-pbe: replay compared {compared} of the {} recorded snapshots (expected identical: every one)",
            recorded.len()
        );
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

schemas::every_argument_has_help!(Cli);

/// A difference for the terminal: `0e0` when none (bit for bit), else to
/// four significant digits (`4.477e-4`, not `4.4774937147526906e-4`).
fn sci(x: f64) -> String {
    if x == 0.0 {
        "0e0".to_owned()
    } else {
        format!("{x:.3e}")
    }
}
