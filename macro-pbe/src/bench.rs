//! `macro-pbe bench`: the work-precision study and the performance figure.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use macro_pbe::integrate::{Integrator, Tolerances};
use macro_pbe::kernels::Shape;
use macro_pbe::problems::{Outcome, Problem, on_grid, reference, relative_l1, solve_at};
use macro_pbe::scheme::Method;
use macro_pbe::solver::{PbeSolver, Rate, SolverConfig};
use plotters::coord::combinators::{BindKeyPoints, IntoLogRange};
use plotters::prelude::*;
use schemas::messages::K0Model;
use schemas::scene::GridChoice;
use serde_json::json;

/// One run of the work-precision study, at one of its problem's two times.
#[derive(Debug, Clone)]
struct Run {
    kernel: String,
    /// 0: about 50 % aggregated, 1: about 95 %.
    time: usize,
    t: f64,
    method: String,
    /// The grid's ratio is 2^(1/q).
    q: u32,
    rtol: f64,
    /// Relative L1 error of the numbers on the pivots.
    error: f64,
    /// Median over the repeats of the wall time from the start to `t`.
    wall_s: f64,
}

/// Timing repeats per run (the median is reported: the machine is shared).
const REPEATS: usize = 5;

fn config(method: Method, cells: usize, ratio: f64, rtol: f64) -> SolverConfig {
    SolverConfig {
        method,
        grid: GridChoice::Geometric,
        cells,
        ratio,
        integrator: Integrator::Auto,
        tol: Tolerances {
            rtol,
            atol: rtol * 1e-3,
        },
        max_lost_volume_fraction: 1e-2,
    }
}

fn moments(numbers: &[f64], pivots: &[f64]) -> [f64; 3] {
    let m = |p: i32| {
        numbers
            .iter()
            .zip(pivots)
            .map(|(n, x)| n * x.powi(p))
            .sum::<f64>()
    };
    [m(0), m(1), m(2)]
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// What the study compares each run with at one time: the numbers on the
/// run's grid and the moments.
struct Truth<'a> {
    problem: Problem,
    /// The converged reference's snapshots, one per time, where there is no closed form.
    reference: Option<&'a [Outcome]>,
}

impl Truth<'_> {
    fn numbers(&self, grid: &macro_pbe::grid::Grid, time: usize, t: f64) -> Vec<f64> {
        match self.reference {
            Some(r) => on_grid(&r[time], grid),
            None => self.problem.exact_at(grid, t).expect("a closed form"),
        }
    }

    fn moments(&self, time: usize, t: f64) -> [f64; 3] {
        match self.reference {
            Some(r) => moments(&r[time].numbers, &r[time].grid.pivots),
            None => self.problem.exact_moments(t).expect("closed-form moments"),
        }
    }
}

pub fn bench(json_only: bool, out_dir: &Path) -> Result<()> {
    std::fs::create_dir_all(out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    let mut runs = Vec::new();
    for problem in [Problem::ConstantScott, Problem::SumGolovin, Problem::Shear] {
        let times = problem.bench_times();
        let x_max = problem.bench_x_max();
        let reference = match problem.exact_moments(times[0]) {
            Some(_) => None,
            None => Some(reference(problem, &times, x_max)?),
        };
        let truth = Truth {
            problem,
            reference: reference.as_deref(),
        };
        for method in [Method::CellAverage, Method::FixedPivot] {
            for q in 1..=4u32 {
                let ratio = 2f64.powf(1.0 / f64::from(q));
                let cells = problem.cells_to(ratio, x_max);
                for rtol in [1e-4, 1e-6, 1e-8] {
                    let c = config(method, cells, ratio, rtol);
                    match work_precision(problem, &truth, c, &times) {
                        Ok(lines) => {
                            for (time, (line, wall_s, error)) in lines.into_iter().enumerate() {
                                println!("{line}");
                                runs.push(Run {
                                    kernel: problem.name().into(),
                                    time,
                                    t: times[time],
                                    method: method.name().into(),
                                    q,
                                    rtol,
                                    error,
                                    wall_s,
                                });
                            }
                        }
                        // a method that fails says so, in the output, and the study goes on
                        Err(e) => println!(
                            "{}",
                            json!({"kernel": problem.name(), "method": method.name(), "cells": cells,
                                   "ratio": ratio, "rtol": rtol, "failed": e.to_string()})
                        ),
                    }
                }
            }
        }
    }
    let perf = performance()?;
    println!("{perf}");
    for line in birth_crossover()? {
        println!("{line}");
    }
    let chart = out_dir.join("work-precision.svg");
    draw(&runs, &chart)?;
    if !json_only {
        eprintln!("macro-pbe: chart written to {}", chart.display());
    }
    Ok(())
}

/// Draws the work-precision chart again from a study's JSON lines (the
/// output of `macro-pbe bench --json`), without running it: the lines with
/// an error and a wall time; the others (failures, the performance and
/// birth-term lines) are passed over.
pub fn redraw(jsonl: &Path, out_dir: &Path) -> Result<()> {
    let text =
        std::fs::read_to_string(jsonl).with_context(|| format!("reading {}", jsonl.display()))?;
    let mut runs = Vec::new();
    for (n, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let v: serde_json::Value = serde_json::from_str(line)
            .with_context(|| format!("{} line {}: not JSON", jsonl.display(), n + 1))?;
        let (Some(error), Some(wall_s)) = (v["error"].as_f64(), v["wall_s"].as_f64()) else {
            continue;
        };
        let field = |key: &str| {
            v[key]
                .clone()
                .as_str()
                .map(str::to_owned)
                .or_else(|| v[key].as_f64().map(|x| x.to_string()))
        };
        let missing = |key: &str| {
            anyhow::anyhow!(
                "{} line {}: no `{key}`; give the output of `macro-pbe bench --json`",
                jsonl.display(),
                n + 1
            )
        };
        let num = |key: &str| v[key].as_f64().ok_or_else(|| missing(key));
        let ratio = num("ratio")?;
        runs.push(Run {
            kernel: field("kernel").ok_or_else(|| missing("kernel"))?,
            time: match v["aggregated"].as_str() {
                Some("50 %") => 0,
                Some("95 %") => 1,
                _ => return Err(missing("aggregated")),
            },
            t: num("t")?,
            method: field("method").ok_or_else(|| missing("method"))?,
            // the ratio is 2^(1/q)
            q: (std::f64::consts::LN_2 / ratio.ln()).round() as u32,
            rtol: num("rtol")?,
            error,
            wall_s,
        });
    }
    if runs.is_empty() {
        anyhow::bail!(
            "{}: no work-precision runs (lines with `error` and `wall_s`)",
            jsonl.display()
        );
    }
    std::fs::create_dir_all(out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    let chart = out_dir.join("work-precision.svg");
    draw(&runs, &chart)?;
    eprintln!(
        "macro-pbe: {} runs, chart written to {}",
        runs.len(),
        chart.display()
    );
    Ok(())
}

/// One configuration run through both times, [`REPEATS`] times: per time
/// its JSON line, median wall time and L1 error.
fn work_precision(
    problem: Problem,
    truth: &Truth,
    c: SolverConfig,
    times: &[f64; 2],
) -> Result<Vec<(serde_json::Value, f64, f64)>> {
    let grid = c.grid(problem.v0())?;
    let start = moments(&problem.initial(&grid), &grid.pivots);
    let mut walls = [Vec::new(), Vec::new()];
    let mut snapshots = Vec::new();
    for repeat in 0..REPEATS {
        let outcomes = solve_at(problem, c.clone(), times)?;
        for (i, o) in outcomes.iter().enumerate() {
            walls[i].push(o.wall_s);
        }
        if repeat == 0 {
            snapshots = outcomes;
        }
    }
    let mut out = Vec::new();
    for (i, o) in snapshots.into_iter().enumerate() {
        let (numbers, grid, lost) = (o.numbers, o.grid, o.volume_lost_m3);
        let (rhs, steps, integrator) = (o.rhs_evals, o.steps, o.integrator);
        let t = times[i];
        let error = relative_l1(&numbers, &truth.numbers(&grid, i, t));
        let m = moments(&numbers, &grid.pivots);
        let e = truth.moments(i, t);
        let wall_s = median(walls[i].clone());
        let aggregated = ["50 %", "95 %"][i];
        let line = json!({
            "kernel": problem.name(), "t": t, "aggregated": aggregated,
            "method": c.method.name(), "ratio": c.ratio, "cells": grid.cells(), "rtol": c.tol.rtol,
            "error": error,
            "mu0_rel_err": m[0] / e[0] - 1.0,
            "mu2_rel_err": m[2] / e[2] - 1.0,
            "mu1_drift": (m[1] + lost) / start[1] - 1.0,
            "lost_volume_fraction": lost / start[1],
            "wall_s": wall_s, "repeats": REPEATS, "rhs_evals": rhs, "steps": steps,
            "integrator": integrator,
        });
        out.push((line, wall_s, error));
    }
    Ok(out)
}

/// The right-hand side by the full pair table against the fast birth
/// terms, shear kernel (best of 15, µs per evaluation), and whether they
/// agree: the exact discrete method on uniform grids of 32 to 4096 cells
/// by FFT, cell average and fixed pivot on √2 and ⁴√2 grids of 8 to 256
/// cells by prefix sums. Where each pays sets
/// [`macro_pbe::scheme::FFT_FROM`] and [`macro_pbe::scheme::BANDED_FROM`].
fn birth_crossover() -> Result<Vec<serde_json::Value>> {
    use macro_pbe::grid::Grid;
    let mut cases: Vec<(&str, Method, Grid)> = Vec::new();
    for n in [32, 64, 128, 256, 512, 1024, 2048, 4096] {
        cases.push(("uniform", Method::ExactDiscrete, Grid::uniform(n, 1e-9)?));
    }
    for method in [Method::CellAverage, Method::FixedPivot] {
        for n in [8, 16, 32, 64, 128] {
            cases.push((
                "ratio 2^(1/2)",
                method,
                Grid::geometric(n, 2f64.sqrt(), 1e-9)?,
            ));
        }
        for n in [16, 32, 64, 128, 256] {
            cases.push((
                "ratio 2^(1/4)",
                method,
                Grid::geometric(n, 2f64.powf(0.25), 1e-9)?,
            ));
        }
    }
    let mut lines = Vec::new();
    for (grid_name, method, grid) in cases {
        let n = grid.cells();
        // a distribution reaching the grid's end, as a long run leaves it
        let y: Vec<f64> = (0..=n)
            .map(|k| {
                if k < n {
                    1e3 * (-(k as f64) / (n as f64 / 6.0)).exp()
                } else {
                    0.0
                }
            })
            .collect();
        let mut results = Vec::new();
        for fast in [false, true] {
            let s = macro_pbe::scheme::Scheme::with_fast_birth(
                method,
                grid.clone(),
                Shape::Shear,
                fast,
            )?;
            let (mut dy, mut work) = (vec![0.0; n + 1], vec![0.0; s.jvp_work_len()]);
            let reps = (4_000_000 / (s.pairs() + 20 * n + 2000)).max(3);
            // best of 15: the machine is shared
            let mut best = f64::INFINITY;
            for _ in 0..15 {
                let started = Instant::now();
                for _ in 0..reps {
                    s.eval(1e-3, std::hint::black_box(&y), &mut dy, &mut work);
                }
                best = best.min(started.elapsed().as_secs_f64() / reps as f64);
            }
            results.push((best, dy, s.pairs()));
        }
        let gross = results[0].1[..n]
            .iter()
            .map(|a| a.abs())
            .fold(0.0, f64::max);
        let diff = results[0].1[..n]
            .iter()
            .zip(&results[1].1)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        let fast = if method == Method::ExactDiscrete {
            "fft"
        } else {
            "prefix sums"
        };
        lines.push(json!({
            "birth_term": format!("{}, shear kernel, {grid_name} grid", method.name()),
            "fast": fast, "cells": n,
            "direct_us": results[0].0 * 1e6, "fast_us": results[1].0 * 1e6,
            "direct_pairs": results[0].2, "fast_pairs": results[1].2,
            "largest_difference_over_largest_rate": diff / gross,
        }));
    }
    Ok(lines)
}

/// 100 geometric cells, shear kernel, the study's aggregation scene: 15000
/// particles over 10 classes (equal volume), η = 20 1/s, K0 = 1e-3,
/// V_bed = 6e-5 m³, from 3 s to 30 s.
fn performance() -> Result<serde_json::Value> {
    let counts = [
        5121.0, 2561.0, 1707.0, 1280.0, 1024.0, 854.0, 732.0, 640.0, 569.0, 512.0,
    ];
    let v0 = std::f64::consts::PI / 6.0 * 1e-9;
    let ratio = 1.1;
    let cells = 100;
    let c = SolverConfig {
        method: Method::CellAverage,
        grid: GridChoice::Geometric,
        cells,
        ratio,
        integrator: Integrator::Auto,
        tol: Tolerances {
            rtol: 1e-6,
            atol: 1e-3,
        },
        max_lost_volume_fraction: 1e-3,
    };
    let classes: Vec<schemas::messages::ClassCount> = counts
        .iter()
        .enumerate()
        .map(|(i, &n)| schemas::messages::ClassCount {
            class: i as u32 + 1,
            count: n as u64,
        })
        .collect();
    let rate = Rate {
        k0: K0Model::constant(1e-3),
        coefficient: 20.0,
        bed_volume_m3: 6e-5,
    };
    // best of 20: the machine is shared
    let mut best = f64::INFINITY;
    let mut stats = None;
    for _ in 0..20 {
        let mut s = PbeSolver::new(c.clone(), Shape::Shear, v0, 3.0, &classes)?;
        let started = Instant::now();
        let st = s.advance_to(30.0, rate)?;
        best = best.min(started.elapsed().as_secs_f64());
        stats = Some(st);
    }
    let st = stats.expect("ran");
    // RHS cost per cell pair, measured alone (the pairs far from the
    // diagonal are summed by prefix sums, not from the table)
    let grid = c.grid(v0)?;
    let scheme = macro_pbe::scheme::Scheme::new(Method::CellAverage, grid.clone(), Shape::Shear)?;
    let y: Vec<f64> = grid.transfer(&classes)?.into_iter().chain([0.0]).collect();
    let mut dy = vec![0.0; y.len()];
    let mut work = vec![0.0; 2 * cells];
    let reps = 2000;
    let started = Instant::now();
    for _ in 0..reps {
        scheme.eval(1e-6, std::hint::black_box(&y), &mut dy, &mut work);
    }
    let per_rhs = started.elapsed().as_secs_f64() / reps as f64;
    // and with every cell occupied (no empty rows to skip): the cost per pair
    let full = vec![1.0; y.len()];
    let started = Instant::now();
    for _ in 0..reps {
        scheme.eval(1e-6, std::hint::black_box(&full), &mut dy, &mut work);
    }
    let per_full_rhs = started.elapsed().as_secs_f64() / reps as f64;
    Ok(json!({
        "performance": "shear, 100 geometric cells (r = 1.1), 15000 particles, 3 s to 30 s",
        "wall_s": best, "steps": st.steps, "rhs_evals": st.rhs_evals, "method": st.method,
        "rhs_s_at_start": per_rhs, "rhs_s_all_cells_occupied": per_full_rhs,
        "cell_pairs": cells * (cells + 1) / 2, "table_pairs": scheme.pairs(),
        "ns_per_cell_pair": per_full_rhs / (cells * (cells + 1) / 2) as f64 * 1e9,
    }))
}

/// The decades that hold [lo, hi]: (10^floor(log lo), 10^ceil(log hi)).
fn decades(lo: f64, hi: f64) -> (f64, f64) {
    let (a, b) = (
        lo.log10().floor(),
        hi.log10().ceil().max(lo.log10().floor() + 1.0),
    );
    (10f64.powf(a), 10f64.powf(b))
}

/// Marker size for a tolerance: larger for tighter.
fn marker_size(rtol: f64) -> i32 {
    match rtol {
        r if r >= 1e-4 => 3,
        r if r >= 1e-6 => 5,
        _ => 7,
    }
}

/// Binds `$m` to a run's marker at `$at` and evaluates `$body`: the
/// marker's shape names the grid (r = 2^(1/q): circle, triangle, square,
/// cross), `$size` the tolerance.
macro_rules! with_marker {
    ($q:expr, $at:expr, $size:expr, $color:expr, |$m:ident| $body:expr) => {{
        let (at, size, color) = ($at, $size, $color);
        match $q {
            1 => {
                let $m = Circle::new(at, size, color.filled());
                $body
            }
            2 => {
                let $m = TriangleMarker::new(at, size + 1, color.filled());
                $body
            }
            3 => {
                let $m = EmptyElement::at(at)
                    + Rectangle::new([(-size, -size), (size, size)], color.stroke_width(1));
                $body
            }
            _ => {
                let $m = Cross::new(at, size, color.stroke_width(1));
                $body
            }
        }
    }};
}

fn draw(runs: &[Run], path: &Path) -> Result<()> {
    let bytes = schemas::chart::font_bytes().map_err(anyhow::Error::msg)?;
    plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
        .map_err(|_| anyhow::anyhow!("the chart font is not a usable TrueType font"))?;
    let root = SVGBackend::new(path, (1320, 890)).into_drawing_area();
    root.fill(&WHITE)?;
    let (plots, legend) = root.split_vertically(800);
    let panels = plots.split_evenly((2, 3));
    let methods = [("cell-average", RED), ("fixed-pivot", BLUE)];
    for (index, panel) in panels.iter().enumerate() {
        let (time, kernel) = (index / 3, ["constant", "sum", "shear"][index % 3]);
        let sel: Vec<&Run> = runs
            .iter()
            .filter(|r| r.kernel == kernel && r.time == time && r.error > 0.0)
            .collect();
        let Some(t) = sel.first().map(|r| r.t) else {
            continue;
        };
        let (wmin, wmax) = sel.iter().fold((f64::MAX, 0f64), |(a, b), r| {
            (a.min(r.wall_s), b.max(r.wall_s))
        });
        let (emin, emax) = sel.iter().fold((f64::MAX, 0f64), |(a, b), r| {
            (a.min(r.error), b.max(r.error))
        });
        let (x0, x1) = decades(wmin, wmax);
        let (y0, y1) = decades(emin, emax);
        // labelled at 1, 2, 5 × 10^k, or at the powers of ten alone where
        // those would crowd (over more than two decades or so)
        let axis = |lo: f64, hi: f64| {
            (lo..hi)
                .log_scale()
                .with_key_points(schemas::chart::log_ticks_at_most(lo, hi, 8))
        };
        let mut chart = ChartBuilder::on(panel)
            .caption(
                format!(
                    "{kernel} kernel, t = {t:.3} ({} aggregated)",
                    ["50 %", "95 %"][time]
                ),
                ("sans-serif", 17),
            )
            .margin(12)
            .x_label_area_size(38)
            .y_label_area_size(60)
            .build_cartesian_2d(axis(x0, x1), axis(y0, y1))?;
        let label = |v: &f64| schemas::chart::log_label(*v);
        chart
            .configure_mesh()
            .x_desc("wall time, median of 5 (s)")
            .y_desc("relative L1 error")
            .x_label_formatter(&label)
            .y_label_formatter(&label)
            .draw()?;
        for (method, color) in methods {
            let mine: Vec<&&Run> = sel.iter().filter(|r| r.method == method).collect();
            // the frontier: the smallest error reached within each wall
            // time, drawn as a step line
            let mut pts: Vec<(f64, f64)> = mine.iter().map(|r| (r.wall_s, r.error)).collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut steps: Vec<(f64, f64)> = Vec::new();
            for &(w, e) in &pts {
                match steps.last() {
                    None => steps.push((w, e)),
                    Some(&(_, best)) if e < best => {
                        steps.push((w, best));
                        steps.push((w, e));
                    }
                    _ => {}
                }
            }
            if let Some(&(_, best)) = steps.last() {
                steps.push((x1, best));
            }
            chart.draw_series(LineSeries::new(steps, color.mix(0.7).stroke_width(2)))?;
            for r in &mine {
                with_marker!(r.q, (r.wall_s, r.error), marker_size(r.rtol), color, |m| {
                    chart.draw_series(std::iter::once(m))
                })?;
            }
        }
    }
    // the legend, below the panels and clear of the data
    let font = ("sans-serif", 15).into_font();
    let mut x = 70;
    for (method, color) in methods {
        legend.draw(&PathElement::new(
            vec![(x, 30), (x + 30, 30)],
            color.stroke_width(2),
        ))?;
        legend.draw(&Text::new(
            method.replace('-', " "),
            (x + 36, 22),
            font.clone(),
        ))?;
        x += 160;
    }
    for (q, label) in [
        (1, "r = 2"),
        (2, "r = 2^(1/2)"),
        (3, "r = 2^(1/3)"),
        (4, "r = 2^(1/4)"),
    ] {
        with_marker!(q, (x + 6, 30), 5, BLACK, |m| legend.draw(&m))?;
        legend.draw(&Text::new(label, (x + 18, 22), font.clone()))?;
        x += 125;
    }
    // a second row: the marker sizes' key and the lines'
    let mut x = 70;
    legend.draw(&Text::new("marker size: rtol", (x, 52), font.clone()))?;
    x += 130;
    for rtol in [1e-4, 1e-6, 1e-8] {
        legend.draw(&Circle::new((x + 6, 60), marker_size(rtol), BLACK.filled()))?;
        legend.draw(&Text::new(
            schemas::chart::log_label(rtol),
            (x + 18, 52),
            font.clone(),
        ))?;
        x += 80;
    }
    legend.draw(&Text::new(
        "line: each method's frontier (the smallest error reached within each wall time)",
        (x + 20, 52),
        font.clone(),
    ))?;
    root.present()?;
    Ok(())
}
