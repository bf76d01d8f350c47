//! `coupler refeed RECORDING --feed KERNEL:EFFICIENCY …`: a recorded run's
//! PBE fed again, in hindsight, as `coupler live` would have fed it had
//! the scene set `coupler.collision_kernel` and `coupler.k0_size` so.
//!
//! Under `micro_policy = "full"` the micro side never hears the kernel,
//! so its windows are what a live run with other kernel settings records
//! too, and the coupler's fits ([`Feeder::feed`]) and the PBE
//! ([`macro_pbe::solver::solver_for`], one interval a window) are pure
//! functions of them. Each feed here is therefore, update for update and
//! snapshot for snapshot, that live run (tested against one), without
//! running the bed again. Each window's PBE is held against the DPM at
//! its end as the live coupler does (`/coupler/comparison`): the L1
//! distance in units of the DPM's Poisson noise, μ0 and μ2; and class 1
//! and class 10 beside the DPM's. With `--seed-runs`, the same scene's
//! runs with other seeds give the yardstick: each one's DPM held against
//! this run's DPM by the same distance (over the PBE's cells, as the
//! feeds' are), the band a PBE within which follows the bed as closely as
//! another run of it does. Written: `refeed.json`, `refeed.svg`.

use std::path::Path;

use anyhow::{Context, Result, bail};
use plotters::prelude::*;
use schemas::messages::{PsdSnapshot, RunDescription, StatsWindow};
use schemas::reader::Recording;
use schemas::scene::{CollisionKernel, K0Size, MicroPolicy, Scene};
use schemas::topics::{RUN, STATS};

use coupler::estimators::comparison::{compare, l1_over_poisson};
use coupler::estimators::feed::Feeder;

/// One feed's windows.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Refed {
    /// `shear:per-pair`: the collision kernel and the efficiency.
    pub feed: String,
    pub windows: Vec<Point>,
    /// What the `auto` choices logged each window, as `coupler live`
    /// logs them on `/foxglove/log` (empty for named feeds).
    pub choices: Vec<String>,
}

/// One window's PBE against the DPM at its end.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Point {
    pub window: u32,
    pub t_s: f64,
    pub l1_over_poisson: f64,
    pub rel_diff_mu0: f64,
    pub rel_diff_mu2: f64,
    pub pbe_mu0: f64,
    pub pbe_mu2_m6: f64,
    /// The PBE's cells (the classes the distance runs over).
    pub pbe_cells: usize,
    /// Classes 1 and 10: the DPM's count and the PBE's number (NaN on a
    /// grid whose cells are not the classes).
    pub class1_dpm: f64,
    pub class1_pbe: f64,
    pub class10_dpm: f64,
    pub class10_pbe: f64,
}

/// `KERNEL:EFFICIENCY` as the scene's keys spell them.
fn parse_feed(text: &str) -> Result<(CollisionKernel, K0Size)> {
    let (k, e) = text.split_once(':').with_context(|| {
        format!("--feed {text:?}: give KERNEL:EFFICIENCY, e.g. shear:per-pair (kernel shear, power or auto; efficiency constant, power-law, per-pair or auto)")
    })?;
    let kernel = match k {
        "shear" => CollisionKernel::Shear,
        "power" => CollisionKernel::Power,
        "auto" => CollisionKernel::Auto,
        _ => bail!("--feed {text:?}: the collision kernel {k:?} is not shear, power or auto"),
    };
    let size = match e {
        "constant" => K0Size::Constant,
        "power-law" => K0Size::PowerLaw,
        "per-pair" => K0Size::PerPair,
        "auto" => K0Size::Auto,
        _ => bail!(
            "--feed {text:?}: the efficiency {e:?} is not constant, power-law, per-pair or auto"
        ),
    };
    Ok((kernel, size))
}

/// `scene` with the feed's collision kernel and efficiency, checked as a
/// scene file with those keys would be.
fn scene_for(scene: &Scene, feed: &str) -> Result<Scene> {
    let (kernel, size) = parse_feed(feed)?;
    let mut scene = scene.clone();
    scene.coupler.collision_kernel = kernel;
    scene.coupler.k0_size = size;
    scene
        .validate()
        .map_err(|e| anyhow::anyhow!("--feed {feed}: {e}"))?;
    Ok(scene)
}

/// The count of `class` in the DPM's classes.
fn dpm_count(w: &StatsWindow, class: u32) -> f64 {
    w.counts_t1
        .iter()
        .find(|c| c.class == class)
        .map_or(0.0, |c| c.count as f64)
}

/// The PBE's number in `class`, where the grid's cell `class − 1` is it.
fn pbe_number(p: &PsdSnapshot, class: usize, v0_m3: f64) -> f64 {
    match (p.pivots_m3.get(class - 1), p.numbers.get(class - 1)) {
        (Some(&x), Some(&n)) if (x / v0_m3 - class as f64).abs() < 1e-9 * class as f64 => n,
        _ => f64::NAN,
    }
}

/// The recording's windows fed as `feed` says, through the PBE.
fn refeed_one(
    scene: &Scene,
    run: &RunDescription,
    stats: &[StatsWindow],
    feed: &str,
) -> Result<Refed> {
    let scene = scene_for(scene, feed)?;
    let mut feeder = Feeder::for_scene(&scene);
    let mut solver = macro_pbe::solver::solver_for(&scene.macro_solver, run)
        .with_context(|| format!("--feed {feed}: the PBE"))?;
    let v0 = scene.v0_m3();
    let mut windows = Vec::with_capacity(stats.len());
    let mut choices = Vec::new();
    for w in stats {
        let (update, _, lines) = feeder.feed(w, &scene.coupler);
        choices.extend(lines);
        let snap = solver
            .advance(&update)
            .with_context(|| format!("--feed {feed}: the PBE at window {}", w.window))?;
        let c = compare(&snap, &w.counts_t1, v0);
        windows.push(Point {
            window: w.window,
            t_s: snap.t_s,
            l1_over_poisson: c.l1_over_poisson,
            rel_diff_mu0: c.rel_diff_mu0,
            rel_diff_mu2: c.rel_diff_mu2,
            pbe_mu0: snap.mu0,
            pbe_mu2_m6: snap.mu2_m6,
            pbe_cells: snap.numbers.len(),
            class1_dpm: dpm_count(w, 1),
            class1_pbe: pbe_number(&snap, 1, v0),
            class10_dpm: dpm_count(w, 10),
            class10_pbe: pbe_number(&snap, 10, v0),
        });
    }
    Ok(Refed {
        feed: feed.to_owned(),
        windows,
        choices,
    })
}

/// Another seed's DPM against this run's, window by window.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SeedDistance {
    pub recording: std::path::PathBuf,
    pub seed: u64,
    /// (t, L1 over this run's Poisson noise) at each window end.
    pub windows: Vec<(f64, f64)>,
}

/// What `refeed.json` holds.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Refeeds {
    pub feeds: Vec<Refed>,
    pub seed_to_seed: Vec<SeedDistance>,
}

/// Another seed's run of `scene`: its seed and its windows, or an error
/// naming it where its scene differs in more than seed and name.
fn seed_run(scene: &Scene, other: &Path) -> Result<(u64, Vec<StatsWindow>)> {
    let rec = Recording::open(other)?;
    let theirs = rec
        .scene()
        .with_context(|| format!("{}: no scene.toml attached", other.display()))??;
    let mut same = theirs.clone();
    same.scene.seed = scene.scene.seed;
    same.scene.name.clone_from(&scene.scene.name);
    if same != *scene {
        bail!(
            "--seed-runs {}: not a run of the same scene with another seed (its scene differs in more than seed and name)",
            other.display()
        );
    }
    Ok((theirs.scene.seed, rec.payloads(STATS)?))
}

/// Another seed's DPM (`theirs`) against this run's (`stats`) at each
/// window end both have, over `cells` classes (the PBE's, so that it
/// reads as the feeds' distances do).
fn seed_distance(
    stats: &[StatsWindow],
    cells: &[usize],
    theirs: &[StatsWindow],
) -> Vec<(f64, f64)> {
    stats
        .iter()
        .zip(cells)
        .filter_map(|(w, &n)| {
            let o = theirs.iter().find(|o| (o.t1_s - w.t1_s).abs() < 1e-9)?;
            let mut numbers = vec![0.0; n];
            for c in &o.counts_t1 {
                if let Some(x) = numbers.get_mut(c.class as usize - 1) {
                    *x = c.count as f64;
                }
            }
            Some((w.t1_s, l1_over_poisson(&numbers, &w.counts_t1)))
        })
        .collect()
}

/// `coupler refeed`: every feed of `feeds` over `recording`'s windows,
/// and each of `seed_runs`' DPM against its DPM; prints each at the times
/// `at_s` (by default the window ends nearest a third and two thirds of
/// the run, and its end), writes `refeed.json` and `refeed.svg`.
pub fn refeed(
    recording: &Path,
    feeds: &[String],
    seed_runs: &[std::path::PathBuf],
    at_s: Option<&[f64]>,
    out: &Path,
) -> Result<()> {
    let rec = Recording::open(recording)?;
    let scene = rec
        .scene()
        .with_context(|| format!("{}: no scene.toml attached", recording.display()))??;
    if scene.coupler.micro_policy != MicroPolicy::Full {
        bail!(
            "{}: its micro side ran under micro_policy = \"{}\", so it stopped or paused on the kernel it was fed: refeed needs a run under \"full\", whose windows no feed changes",
            recording.display(),
            scene.coupler.micro_policy.name()
        );
    }
    let run = rec
        .payloads(RUN)?
        .into_iter()
        .next()
        .with_context(|| format!("{}: no run description (/micro/run)", recording.display()))?;
    let stats: Vec<StatsWindow> = rec.payloads(STATS)?;
    if stats.is_empty() {
        bail!("{}: no statistics windows", recording.display());
    }
    for f in feeds {
        scene_for(&scene, f)?;
    }
    let seeds = seed_runs
        .iter()
        .map(|r| Ok((r, seed_run(&scene, r)?)))
        .collect::<Result<Vec<_>>>()?;
    let ends: Vec<f64> = stats.iter().map(|w| w.t1_s).collect();
    let thirds: Vec<f64> = [1.0 / 3.0, 2.0 / 3.0, 1.0]
        .iter()
        .map(|f| {
            let t = ends[0] + f * (ends[ends.len() - 1] - ends[0]);
            ends.iter()
                .copied()
                .min_by(|a, b| (a - t).abs().total_cmp(&(b - t).abs()))
                .expect("windows")
        })
        .collect();
    let at_s = at_s.unwrap_or(&thirds);
    if let Some(t) = at_s
        .iter()
        .find(|&&t| !stats.iter().any(|w| (w.t1_s - t).abs() < 1e-9))
    {
        bail!(
            "--at {t}: no window of {} ends there (its windows end at {} … {} s)",
            recording.display(),
            stats[0].t1_s,
            stats[stats.len() - 1].t1_s
        );
    }
    let rows = feeds
        .iter()
        .map(|f| refeed_one(&scene, &run, &stats, f))
        .collect::<Result<Vec<_>>>()?;
    let cells: Vec<usize> = rows[0].windows.iter().map(|p| p.pbe_cells).collect();
    let seeds = seeds
        .into_iter()
        .map(|(r, (seed, theirs))| SeedDistance {
            recording: r.clone(),
            seed,
            windows: seed_distance(&stats, &cells, &theirs),
        })
        .collect();
    let all = Refeeds {
        feeds: rows,
        seed_to_seed: seeds,
    };
    let json = out.join("refeed.json");
    crate::commands::write_json(&json, &all)?;
    let svg = out.join("refeed.svg");
    plot(&all, &svg)?;
    let rows = &all.feeds;
    println!(
        "feed                     t (s)   L1/Poisson   μ0         μ2         class 1 DPM, PBE    class 10 DPM, PBE"
    );
    for s in &all.seed_to_seed {
        for &t in at_s {
            if let Some((_, d)) = s.windows.iter().find(|(u, _)| (u - t).abs() < 1e-9) {
                println!(
                    "{:<24} {:>5}   {:>10.2}   (the DPM of seed {} against this run's)",
                    "seed to seed", t, d, s.seed
                );
            }
        }
    }
    for r in rows {
        for &t in at_s {
            let Some(p) = r.windows.iter().find(|p| (p.t_s - t).abs() < 1e-9) else {
                continue;
            };
            println!(
                "{:<24} {:>5}   {:>10.2}   {:>+8.2} %  {:>+8.1} %  {:>6.0}, {:>6.0}      {:>6.0}, {:>6.0}",
                r.feed,
                t,
                p.l1_over_poisson,
                100.0 * p.rel_diff_mu0,
                100.0 * p.rel_diff_mu2,
                p.class1_dpm,
                p.class1_pbe,
                p.class10_dpm,
                p.class10_pbe
            );
        }
    }
    println!("written: {} and {}", json.display(), svg.display());
    Ok(())
}

/// The distance over time, one line a feed, the seeds' band in grey.
fn plot(all: &Refeeds, path: &Path) -> Result<()> {
    let rows = &all.feeds;
    crate::commands::report::font()?;
    let root = SVGBackend::new(path, (900, 480)).into_drawing_area();
    root.fill(&WHITE)?;
    let points = || rows.iter().flat_map(|r| r.windows.iter());
    let t_max = points().map(|p| p.t_s).fold(0.0, f64::max);
    let seed_max = all
        .seed_to_seed
        .iter()
        .flat_map(|s| s.windows.iter().map(|w| w.1))
        .fold(0.0, f64::max);
    let y_max = points()
        .map(|p| p.l1_over_poisson)
        .filter(|y| y.is_finite())
        .fold(seed_max, f64::max)
        * 1.15
        + 1e-3;
    let mut chart =
        crate::commands::report::chart_on(&root, "the PBE against the DPM, fed in hindsight")
            .build_cartesian_2d(0.0..t_max * 1.02, 0.0..y_max)?;
    chart
        .configure_mesh()
        .light_line_style(RGBColor(238, 238, 238))
        .x_desc("t (s)")
        .y_desc("L1 / the DPM's Poisson noise, per class")
        .draw()?;
    // the seeds' band: from the lowest to the highest seed distance at
    // each window end
    if !all.seed_to_seed.is_empty() {
        let ts: Vec<f64> = all.seed_to_seed[0].windows.iter().map(|w| w.0).collect();
        let at = |t: f64, pick: fn(f64, f64) -> f64, start: f64| {
            all.seed_to_seed
                .iter()
                .filter_map(|s| s.windows.iter().find(|w| (w.0 - t).abs() < 1e-9))
                .fold(start, |a, w| pick(a, w.1))
        };
        let mut outline: Vec<(f64, f64)> = ts.iter().map(|&t| (t, at(t, f64::max, 0.0))).collect();
        outline.extend(
            ts.iter()
                .rev()
                .map(|&t| (t, at(t, f64::min, f64::INFINITY))),
        );
        let grey = RGBColor(200, 200, 200);
        chart
            .draw_series(std::iter::once(Polygon::new(
                outline,
                grey.mix(0.6).filled(),
            )))?
            .label(format!("seed to seed ({} runs)", all.seed_to_seed.len()))
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 18, y + 5)], grey.filled()));
    }
    let colours = crate::commands::report::TAB10;
    for (k, r) in rows.iter().enumerate() {
        let c = colours[k % colours.len()];
        chart
            .draw_series(LineSeries::new(
                r.windows.iter().map(|p| (p.t_s, p.l1_over_poisson)),
                c.stroke_width(2),
            ))?
            .label(r.feed.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
    }
    crate::commands::report::legend_at(&mut chart, SeriesLabelPosition::UpperLeft)?;
    root.present()?;
    Ok(())
}
