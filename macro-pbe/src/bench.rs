//! `macro-pbe bench`: the work-precision study and the performance figure.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use macro_pbe::integrate::{Integrator, Tolerances};
use macro_pbe::kernels::Shape;
use macro_pbe::problems::{Problem, on_grid, reference, relative_l1, solve};
use macro_pbe::scheme::Method;
use macro_pbe::solver::{PbeSolver, Rate, SolverConfig};
use plotters::prelude::*;
use schemas::messages::K0Model;
use schemas::scene::GridChoice;
use serde_json::json;

#[derive(Debug, Clone)]
struct Run {
    kernel: &'static str,
    method: &'static str,
    cells: usize,
    rtol: f64,
    error: f64,
    wall_s: f64,
    rhs_evals: u64,
    steps: u64,
}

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

pub fn bench(json_only: bool, out_dir: &Path) -> Result<()> {
    std::fs::create_dir_all(out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    let mut runs = Vec::new();
    for problem in [Problem::ConstantScott, Problem::SumGolovin, Problem::Shear] {
        let fine = match problem
            .exact_cells(&config(Method::CellAverage, 2, 2.0, 1e-6).grid(problem.v0())?)
        {
            Some(_) => None,
            None => Some(reference(problem)?),
        };
        for method in [Method::CellAverage, Method::FixedPivot] {
            for q in [1.0, 2.0, 4.0] {
                let ratio = 2f64.powf(1.0 / q);
                let cells = problem.cells_for_ratio(ratio);
                for rtol in [1e-4, 1e-6, 1e-8] {
                    let c = config(method, cells, ratio, rtol);
                    let out = solve(problem, c.clone())?;
                    let exact = match (&fine, problem.exact_cells(&out.grid)) {
                        (_, Some(e)) => e,
                        (Some(f), None) => on_grid(f, &out.grid),
                        (None, None) => unreachable!("a problem has a closed form or a reference"),
                    };
                    let r = Run {
                        kernel: problem.name(),
                        method: method.name(),
                        cells,
                        rtol,
                        error: relative_l1(&out.numbers, &exact),
                        wall_s: out.wall_s,
                        rhs_evals: out.rhs_evals,
                        steps: out.steps,
                    };
                    let line = json!({
                        "kernel": r.kernel, "method": r.method, "cells": r.cells, "rtol": r.rtol,
                        "error": r.error, "wall_s": r.wall_s, "rhs_evals": r.rhs_evals, "steps": r.steps,
                        "integrator": out.integrator,
                    });
                    println!("{line}");
                    runs.push(r);
                }
            }
        }
    }
    let perf = performance()?;
    println!("{perf}");
    let chart = out_dir.join("work-precision.svg");
    draw(&runs, &chart)?;
    if !json_only {
        eprintln!("macro-pbe: chart written to {}", chart.display());
    }
    Ok(())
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
    // RHS cost per cell pair, measured alone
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
        "rhs_s_at_start": per_rhs, "rhs_s_all_cells_occupied": per_full_rhs, "pairs": scheme.pairs(),
        "ns_per_pair": per_full_rhs / scheme.pairs() as f64 * 1e9,
    }))
}

fn draw(runs: &[Run], path: &Path) -> Result<()> {
    let bytes = schemas::chart::font_bytes().map_err(anyhow::Error::msg)?;
    plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
        .map_err(|_| anyhow::anyhow!("the chart font is not a usable TrueType font"))?;
    let root = SVGBackend::new(path, (1200, 420)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((1, 3));
    for (panel, kernel) in panels.iter().zip(["constant", "sum", "shear"]) {
        let sel: Vec<&Run> = runs
            .iter()
            .filter(|r| r.kernel == kernel && r.error > 0.0)
            .collect();
        let (wmin, wmax) = sel.iter().fold((f64::MAX, 0f64), |(a, b), r| {
            (a.min(r.wall_s), b.max(r.wall_s))
        });
        let (emin, emax) = sel.iter().fold((f64::MAX, 0f64), |(a, b), r| {
            (a.min(r.error), b.max(r.error))
        });
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("{kernel} kernel"), ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(
                (wmin * 0.8..wmax * 1.25).log_scale(),
                (emin * 0.8..emax * 1.25).log_scale(),
            )?;
        chart
            .configure_mesh()
            .x_desc("wall time (s)")
            .y_desc("relative L1 error")
            .x_labels(6)
            .y_labels(8)
            .x_label_formatter(&|v| format!("{v:.0e}"))
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .draw()?;
        for (method, color) in [("cell-average", RED), ("fixed-pivot", BLUE)] {
            // every run a dot; the line is the method's frontier: the
            // smallest error reached within each wall time
            let mut pts: Vec<(f64, f64)> = sel
                .iter()
                .filter(|r| r.method == method)
                .map(|r| (r.wall_s, r.error))
                .collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut frontier: Vec<(f64, f64)> = Vec::new();
            for &(w, e) in &pts {
                if frontier.last().is_none_or(|&(_, best)| e < best) {
                    frontier.push((w, e));
                }
            }
            chart
                .draw_series(LineSeries::new(frontier, color.stroke_width(2)))?
                .label(method)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}
