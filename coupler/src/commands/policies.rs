//! `coupler policies FULL RUN…`: what stopping the micro side early costs
//! [docs/model.md §3.1]. FULL is a recording of a scene run under
//! `micro_policy = "full"`; each RUN the same scene (same seed) under
//! another policy or tolerance. At each time of `--at`, each run's PBE is
//! held against FULL's DPM: the L1 distance of the class numbers in units
//! of the DPM's Poisson noise (Σ_k |N_k^PBE − N_k^DPM| / Σ_k √max(N_k^DPM, 1),
//! as `/coupler/comparison`) and the relative errors of μ0 and μ2; beside
//! them the run's cost: the events its micro side simulated (its windows'
//! `events` summed: collision candidates of the well-mixed sampler, events
//! of a bed), its CPU time (the windows' `cpu_s` summed), its wall time and
//! the macro side's, and where its micro side stopped. The chart's axis is
//! the events: a pure function of the scene and seed, so runs made at
//! different times compare; CPU time is not (on the shared 2-core machine
//! the same run measured 2.25, 3.46 and 5.38 s of CPU at different times,
//! since the other programs' load slows its cores too). FULL itself is the first row: its own
//! PBE's distance from its own DPM is the model's error, which no policy
//! can go below. Written: `policies.json` and `policies.svg`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use plotters::prelude::*;
use schemas::messages::{PsdSnapshot, StatsWindow};
use schemas::reader::Recording;
use schemas::scene::{MicroPolicy, Scene};
use schemas::topics::{PSD, STATS};

use coupler::estimators::comparison::compare;

/// One recording of the chart.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PolicyRun {
    pub recording: PathBuf,
    /// `full`, `until-converged ±10 %` or `bursts ±10 %, 2 windows every 5 s`.
    pub label: String,
    pub policy: String,
    pub converged_within: Option<f64>,
    /// The end of the micro side's last window (its own clock) when it
    /// stopped before the scene's end, s.
    pub micro_stopped_at_s: Option<f64>,
    /// The events the micro side simulated, its windows' `events` summed.
    pub micro_events: u64,
    /// The micro side's windows' CPU times, summed, s (None for a
    /// recording made before windows carried it).
    pub micro_cpu_s: Option<f64>,
    /// The micro side's windows' wall times, summed, s.
    pub micro_wall_s: f64,
    /// The macro side's intervals' wall times, summed, s.
    pub macro_wall_s: f64,
    pub errors: Vec<ErrorAt>,
}

/// A run's PBE against the full run's DPM at one time.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct ErrorAt {
    pub t_s: f64,
    pub l1_over_poisson: f64,
    pub rel_diff_mu0: f64,
    pub rel_diff_mu2: f64,
}

struct Loaded {
    scene: Scene,
    stats: Vec<StatsWindow>,
    psd: Vec<PsdSnapshot>,
}

fn load(path: &Path) -> Result<Loaded> {
    let rec = Recording::open(path)?;
    let scene = rec
        .scene()
        .with_context(|| format!("{}: no scene.toml attached", path.display()))??;
    Ok(Loaded {
        scene,
        stats: rec.payloads(STATS)?,
        psd: rec.payloads(PSD)?,
    })
}

/// The element of `v` whose time `t(x)` is `t_s` (to a nanosecond).
fn at<T>(v: &[T], t_s: f64, t: impl Fn(&T) -> f64) -> Option<&T> {
    v.iter().find(|x| (t(x) - t_s).abs() < 1e-9)
}

/// The chart's rows: `full` first, then each of `runs`, at the times `at_s`.
pub fn measure(full: &Path, runs: &[PathBuf], at_s: &[f64]) -> Result<Vec<PolicyRun>> {
    let reference = load(full)?;
    if reference.scene.coupler.micro_policy != MicroPolicy::Full {
        bail!(
            "{}: not a full run (its micro_policy is {}); give the run of the scene under `full` first",
            full.display(),
            reference.scene.coupler.micro_policy.name()
        );
    }
    let mut out = vec![row(full, &reference, &reference, full, at_s)?];
    for path in runs {
        let run = load(path)?;
        let (a, b) = (&run.scene, &reference.scene);
        if a.scene.seed != b.scene.seed
            || a.particles != b.particles
            || a.time != b.time
            || a.scene.model != b.scene.model
        {
            bail!(
                "{} is not a run of the scene of {} (seed, particles, model or times differ)",
                path.display(),
                full.display()
            );
        }
        out.push(row(path, &run, &reference, full, at_s)?);
    }
    Ok(out)
}

/// One run's row: its PBE against the reference's DPM at each of `at_s`.
fn row(
    path: &Path,
    run: &Loaded,
    reference: &Loaded,
    full: &Path,
    at_s: &[f64],
) -> Result<PolicyRun> {
    let v0 = reference.scene.v0_m3();
    let mut errors = Vec::new();
    for &t in at_s {
        let dpm = at(&reference.stats, t, |w| w.t1_s)
            .with_context(|| format!("{}: no statistics window ends at {t} s", full.display()))?;
        let pbe = at(&run.psd, t, |p| p.t_s)
            .with_context(|| format!("{}: no PSD snapshot at {t} s", path.display()))?;
        let c = compare(pbe, &dpm.counts_t1, v0);
        errors.push(ErrorAt {
            t_s: t,
            l1_over_poisson: c.l1_over_poisson,
            rel_diff_mu0: c.rel_diff_mu0,
            rel_diff_mu2: c.rel_diff_mu2,
        });
    }
    let policy = run.scene.coupler.micro_policy;
    let within = policy
        .awaits_verdicts()
        .then_some(run.scene.coupler.converged_within);
    let last_t1 = run.stats.last().map_or(0.0, |w| w.t1_s);
    let c = &run.scene.coupler;
    Ok(PolicyRun {
        recording: path.to_owned(),
        label: match (policy, within) {
            (MicroPolicy::Bursts, Some(w)) => format!(
                "bursts ±{} %, {} windows every {} s",
                100.0 * w,
                c.burst_windows,
                c.burst_every_s
            ),
            (_, Some(w)) => format!("{} ±{} %", policy.name(), 100.0 * w),
            (_, None) => policy.name().to_owned(),
        },
        policy: policy.name().to_owned(),
        converged_within: within,
        micro_stopped_at_s: (last_t1 < run.scene.time.end_s - 1e-9).then_some(last_t1),
        micro_events: run.stats.iter().map(|w| w.events).sum(),
        micro_cpu_s: run
            .stats
            .iter()
            .all(|w| w.cpu_s > 0.0)
            .then(|| run.stats.iter().map(|w| w.cpu_s).sum()),
        micro_wall_s: run.stats.iter().map(|w| w.wall_s).sum(),
        macro_wall_s: run.psd.iter().map(|p| p.solver.wall_s).sum(),
        errors,
    })
}

/// `coupler policies`: the rows, `policies.json` and `policies.svg` in `out`.
pub fn policies(full: &Path, runs: &[PathBuf], at_s: &[f64], out: &Path) -> Result<()> {
    if at_s.is_empty() {
        bail!("--at: give the times to compare at, e.g. --at 10,20,30");
    }
    let rows = measure(full, runs, at_s)?;
    let json = out.join("policies.json");
    crate::commands::write_json(&json, &rows)?;
    let svg = out.join("policies.svg");
    plot(&rows, &svg)?;
    for r in &rows {
        let errs: Vec<String> = r
            .errors
            .iter()
            .map(|e| {
                format!(
                    "{} s: L1 {:.2}, μ0 {:+.2} %, μ2 {:+.1} %",
                    e.t_s,
                    e.l1_over_poisson,
                    100.0 * e.rel_diff_mu0,
                    100.0 * e.rel_diff_mu2
                )
            })
            .collect();
        let cost = match r.micro_cpu_s {
            Some(c) => format!(
                "{:.3e} events, {c:.2} s of CPU, {:.2} s of wall",
                r.micro_events as f64, r.micro_wall_s
            ),
            None => format!(
                "{:.3e} events, {:.2} s of wall",
                r.micro_events as f64, r.micro_wall_s
            ),
        };
        println!(
            "{}: micro side {cost}{}; macro side {:.1} s of wall; {}",
            r.label,
            r.micro_stopped_at_s
                .map(|t| format!(", stopped at {t} s"))
                .unwrap_or_default(),
            r.macro_wall_s,
            errs.join("; ")
        );
    }
    println!("written: {} and {}", json.display(), svg.display());
    Ok(())
}

fn plot(rows: &[PolicyRun], path: &Path) -> Result<()> {
    crate::commands::report::font()?;
    let full = SVGBackend::new(path, (1040, 480)).into_drawing_area();
    full.fill(&WHITE)?;
    // the chart at the left, the key of the numbered runs at the right
    let (root, key) = full.split_horizontally(760);
    // the work in millions of events, which the machine's load does not
    // change (CPU time does)
    let cost = |r: &PolicyRun| (r.micro_events as f64 / 1e6).max(1e-6);
    let (wmin, wmax) = rows
        .iter()
        .map(cost)
        .fold((f64::INFINITY, 0.0f64), |a, w| (a.0.min(w), a.1.max(w)));
    let ymax = rows
        .iter()
        .flat_map(|r| r.errors.iter().map(|e| e.l1_over_poisson))
        .filter(|x| x.is_finite())
        .fold(0.0, f64::max)
        * 1.5
        + 1e-3;
    let mut chart = crate::commands::report::chart_on(
        &root,
        "the PBE against the full run's DPM, by the micro side's work",
    )
    .build_cartesian_2d(
        crate::commands::report::log_axis(wmin * 0.7, wmax * 1.6),
        0.0..ymax,
    )?;
    chart
        .configure_mesh()
        .light_line_style(RGBColor(238, 238, 238))
        .x_desc("events the micro side simulated (millions)")
        .x_label_formatter(&|x| format!("{x}"))
        .y_desc("L1 / Poisson noise")
        .draw()?;
    let colours = crate::commands::report::TAB10;
    let times: Vec<f64> = rows
        .first()
        .map(|r| r.errors.iter().map(|e| e.t_s).collect())
        .unwrap_or_default();
    for (k, &t) in times.iter().enumerate() {
        let c = colours[k % colours.len()];
        chart
            .draw_series(rows.iter().filter_map(|r| {
                let e = r.errors.get(k)?;
                Some(Circle::new((cost(r), e.l1_over_poisson), 5, c.filled()))
            }))?
            .label(format!("t = {t} s"))
            .legend(move |(x, y)| Circle::new((x + 9, y), 5, c.filled()));
    }
    // each run numbered above its highest dot, runs at one point (the
    // same work and errors: e.g. tolerances that stopped at one window)
    // under one label; the numbers' key at the right (whole labels over
    // the dots collided where runs cost alike)
    let top = |r: &PolicyRun| {
        r.errors
            .iter()
            .map(|e| e.l1_over_poisson)
            .filter(|x| x.is_finite())
            .fold(0.0, f64::max)
    };
    let mut points: Vec<(f64, f64, Vec<usize>)> = Vec::new();
    for (k, r) in rows.iter().enumerate() {
        let (x, y) = (cost(r), top(r));
        match points
            .iter_mut()
            .find(|p| (p.0 / x - 1.0).abs() < 0.01 && (p.1 - y).abs() < 0.01 * ymax)
        {
            Some(p) => p.2.push(k + 1),
            None => points.push((x, y, vec![k + 1])),
        }
    }
    chart.draw_series(points.iter().map(|(x, y, ks)| {
        let names: Vec<String> = ks.iter().map(|k| k.to_string()).collect();
        Text::new(
            names.join(", "),
            (*x, y + 0.03 * ymax),
            TextStyle::from(("sans-serif", 12).into_font()).pos(
                plotters::style::text_anchor::Pos::new(
                    plotters::style::text_anchor::HPos::Center,
                    plotters::style::text_anchor::VPos::Bottom,
                ),
            ),
        )
    }))?;
    let font = ("sans-serif", 12).into_font();
    key.draw(&Text::new("runs", (10, 40), font.clone()))?;
    for (k, r) in rows.iter().enumerate() {
        key.draw(&Text::new(
            format!("{}  {}", k + 1, r.label),
            (10, 62 + 18 * k as i32),
            font.clone(),
        ))?;
    }
    crate::commands::report::legend_at(&mut chart, SeriesLabelPosition::UpperLeft)?;
    full.present()?;
    Ok(())
}
