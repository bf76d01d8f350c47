//! `coupler report RUN.mcap --out DIR`: an HTML page with SVG figures of a
//! recording, and `coupler compare A.mcap B.mcap`: the differences of two.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result, bail};
use plotters::prelude::*;
use schemas::messages::{KernelUpdate, PsdSnapshot, RunDescription, StatsWindow};
use schemas::reader::Recording;
use schemas::topics::{KERNEL, PSD, RUN, STATS};

use coupler::estimators::eta_fit::shear_kernel_m3;
use coupler::estimators::feed::RATE_FIT_MIN_WINDOWS;
use coupler::estimators::size_efficiency::{MergedVolume, SizeLaw, by_merged_volume, fit_size_law};
use coupler::estimators::tally::Tally;

type Plot<'a> = DrawingArea<SVGBackend<'a>, plotters::coord::Shift>;

struct Data {
    run: RunDescription,
    stats: Vec<StatsWindow>,
    kernels: Vec<KernelUpdate>,
    psd: Vec<PsdSnapshot>,
    summary: std::collections::BTreeMap<String, String>,
    /// What the well-mixed scene sets (the truth its measurements are
    /// held against), from the recording's scene attachment.
    truth: Option<schemas::scene::WellMixed>,
    /// A bed scene's flow step, s (for its collisions per particle per step).
    flow_step_s: Option<f64>,
    /// Times at which the distributions figure also shows micro and macro, s.
    at: Vec<f64>,
}

fn load(path: &Path) -> Result<Data> {
    let rec = Recording::open(path)?;
    let run = rec
        .messages(RUN)?
        .into_iter()
        .next()
        .with_context(|| format!("{}: no run description (/micro/run)", path.display()))?
        .1;
    let scene = rec.scene().and_then(Result::ok);
    Ok(Data {
        run,
        stats: rec.payloads(STATS)?,
        kernels: rec.payloads(KERNEL)?,
        psd: rec.payloads(PSD)?,
        summary: rec.metadata.get("summary").cloned().unwrap_or_default(),
        flow_step_s: scene
            .as_ref()
            .and_then(|s| s.bed.as_ref())
            .map(|b| b.flow_step_s),
        truth: scene.and_then(|scene| scene.well_mixed),
        at: Vec::new(),
    })
}

/// A bed whose collisions are enduring contacts, when it is one: its η is
/// not a shear collision rate ([`crate::commands::enduring_contacts`]).
fn enduring_contacts(d: &Data) -> Option<String> {
    use crate::commands::enduring_contacts::{per_particle_step, warning_if};
    warning_if(per_particle_step(&d.stats, d.flow_step_s?)?)
}

/// The merge attempts refused for lack of room, when there were any: why a
/// bed's K0 (merges per collision) lies below its scene's p.
fn refusals_row(d: &Data) -> String {
    let (mut merged, mut refused) = (0u64, 0u64);
    for p in d.stats.iter().flat_map(|w| &w.pairs) {
        merged += p.aggregations;
        refused += p.refusals;
    }
    if refused == 0 {
        return String::new();
    }
    format!(
        "<tr><th>merge attempts refused for lack of room</th><td>{refused} of {} ({:.1} %): \
         K0 counts the merges per collision, so it lies below the merge probability by this share</td></tr>",
        merged + refused,
        100.0 * refused as f64 / (merged + refused) as f64
    )
}

/// The efficiency as a power of the merged volume, when the run merged at
/// two merged volumes at least ([`coupler::estimators::size_efficiency`]).
fn size_law(d: &Data) -> Option<(Vec<MergedVolume>, SizeLaw)> {
    let data = by_merged_volume(&d.stats, d.run.aggregation_from_s);
    let law = fit_size_law(&data)?;
    Some((data, law))
}

fn size_law_row(d: &Data) -> String {
    let Some((_, law)) = size_law(d) else {
        return String::new();
    };
    format!(
        "<tr><th>efficiency by merged size</th><td>E(v) = {:.3e} (v/V0)<sup>−α</sup>, \
         α = {:.2}, 95 % [{:.2}, {:.2}] over {} merges (Poisson ML, merges per collision by merged volume v: \
         efficiency.svg); α ≠ 0 means K0 depends on size, which a K0(t) · shear kernel cannot follow</td></tr>",
        law.e1, law.alpha, law.alpha_ci95.lo, law.alpha_ci95.hi, law.merges
    )
}

/// Merges per collision against the merged volume (log–log), with their
/// exact 95 % Poisson intervals, the fitted power law and the run's K0.
fn efficiency_by_size(d: &Data, area: &Plot) -> Result<()> {
    use coupler::stats::intervals::poisson_mean;
    let Some((data, law)) = size_law(d) else {
        area.draw(&Text::new(
            "no merges at two merged volumes: no efficiency by size",
            (20, 20),
            ("sans-serif", 16),
        ))?;
        return Ok(());
    };
    let points: Vec<(f64, f64, f64, f64)> = data
        .iter()
        .filter(|m| m.merges > 0)
        .map(|m| {
            let ci = poisson_mean(m.merges, 0.05);
            let c = m.collisions;
            (m.v_in_v0, m.merges as f64 / c, ci.lo / c, ci.hi / c)
        })
        .collect();
    let (v0, v1) = (
        points.iter().map(|p| p.0).fold(f64::MAX, f64::min) * 0.8,
        points.iter().map(|p| p.0).fold(0.0, f64::max) * 1.25,
    );
    // the estimates and the law in view; a bar of a single merge may run off
    let lo = points.iter().map(|p| p.1).fold(law.at(v1), f64::min) * 0.3;
    let hi = points.iter().map(|p| p.3).fold(law.at(v0), f64::max) * 1.3;
    let mut chart = chart_on(
        area,
        &format!(
            "merges per collision by merged volume: E(v) = {:.3e} (v/V0)^-α, α = {:.2} [{:.2}, {:.2}]",
            law.e1, law.alpha, law.alpha_ci95.lo, law.alpha_ci95.hi
        ),
    )
    .build_cartesian_2d(log_axis(v0, v1), log_axis(lo, hi))?;
    chart
        .configure_mesh()
        .x_desc("merged volume v / V0")
        .y_desc("merges per collision")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| schemas::chart::log_label(*v))
        .draw()?;
    chart
        .draw_series(points.iter().map(|&(v, e, l, h)| {
            ErrorBar::new_vertical(v, l.max(lo), e, h.min(hi), BLACK.filled(), 4)
        }))?
        .label("measured, 95 % Poisson interval")
        .legend(|(x, y)| Circle::new((x + 10, y), 3, BLACK.filled()));
    let line = (0..=100).map(|s| {
        let v = v0 * (v1 / v0).powf(s as f64 / 100.0);
        (v, law.at(v))
    });
    chart
        .draw_series(LineSeries::new(line, RED.stroke_width(2)))?
        .label("power law, Poisson ML")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
    let merges: u64 = data.iter().map(|m| m.merges).sum();
    let collisions: f64 = data.iter().map(|m| m.collisions).sum();
    if collisions > 0.0 && merges > 0 {
        let k0 = merges as f64 / collisions;
        chart
            .draw_series(LineSeries::new([(v0, k0), (v1, k0)], BLUE.stroke_width(1)))?
            .label(format!("one K0 for all: {k0:.3e}"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
    }
    legend_at(&mut chart, SeriesLabelPosition::LowerLeft)
}

pub(crate) fn font() -> Result<()> {
    let bytes = schemas::chart::font_bytes().map_err(anyhow::Error::msg)?;
    plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
        .map_err(|_| anyhow::anyhow!("the chart font is not a usable TrueType font"))
}

/// The legend box every figure uses.
fn legend<'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, SVGBackend<'a>, CT>,
) -> Result<()> {
    legend_at(chart, SeriesLabelPosition::MiddleRight)
}

/// The legend box, at `position`.
pub(crate) fn legend_at<'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, SVGBackend<'a>, CT>,
    position: SeriesLabelPosition,
) -> Result<()> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(position)
        .draw()?;
    Ok(())
}

/// A chart on `area` with the figures' caption font, margin and label areas.
pub(crate) fn chart_on<'a, 'b>(
    area: &'a DrawingArea<SVGBackend<'b>, plotters::coord::Shift>,
    caption: &str,
) -> ChartBuilder<'a, 'b, SVGBackend<'b>> {
    let mut b = ChartBuilder::on(area);
    b.caption(caption, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(55);
    b
}

/// A logarithmic axis over `lo..hi` labelled at 1, 2 and 5 × 10^k (plotters'
/// own log axis labels only powers of ten, so a range within one decade had
/// one label or none).
pub(crate) fn log_axis(
    lo: f64,
    hi: f64,
) -> plotters::coord::combinators::WithKeyPoints<plotters::coord::combinators::LogCoord<f64>> {
    use plotters::coord::combinators::{BindKeyPoints, IntoLogRange};
    (lo..hi)
        .log_scale()
        .with_key_points(schemas::chart::log_ticks(lo, hi))
}

fn range(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = v
        .filter(|x| x.is_finite())
        .fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x), b.max(x)));
    if lo > hi {
        (0.0, 1.0)
    } else if lo == hi {
        (
            lo - 0.5 * lo.abs().max(1e-300),
            hi + 0.5 * hi.abs().max(1e-300),
        )
    } else {
        let pad = 0.05 * (hi - lo);
        (lo - pad, hi + pad)
    }
}

/// Measured collision frequency K'_ij and fitted ηK_ij over the classes
/// present at the start (the pairs the study fits), as two heat maps.
fn collision_surface(d: &Data, area: &Plot) -> Result<()> {
    let mut t = Tally::default();
    for w in &d.stats {
        t.add(w, w.t0_s >= d.run.aggregation_from_s);
    }
    let classes = d.run.initial.iter().map(|c| c.class).max().unwrap_or(1);
    let eta = d.kernels.last().map_or(0.0, |k| k.eta_per_s);
    let mut measured = vec![vec![f64::NAN; classes as usize]; classes as usize];
    for (&(i, j), p) in &t.pairs {
        if i <= classes && j <= classes && p.exposure_per_volume > 0.0 {
            let k = p.collisions as f64 / p.exposure_per_volume;
            measured[i as usize - 1][j as usize - 1] = k;
            measured[j as usize - 1][i as usize - 1] = k;
        }
    }
    let fitted: Vec<Vec<f64>> = (1..=classes)
        .map(|i| {
            (1..=classes)
                .map(|j| eta * shear_kernel_m3(i, j, d.run.v0_m3))
                .collect()
        })
        .collect();
    let all = measured
        .iter()
        .chain(&fitted)
        .flatten()
        .copied()
        .filter(|x| x.is_finite() && *x > 0.0);
    let (lo, hi) = all.fold((f64::MAX, 0f64), |(a, b), x| (a.min(x), b.max(x)));
    // both maps on one logarithmic colour scale, drawn at the right
    let (maps, bar) = area.split_horizontally(area.dim_in_pixel().0.saturating_sub(110));
    let halves = maps.split_evenly((1, 2));
    // one segment per class, labelled at its middle
    let class_axis = || (1..classes).into_segmented();
    for (panel, (title, m)) in halves.iter().zip([
        ("measured K'(i,j) (m³/s)", &measured),
        ("fitted ηK(i,j) (m³/s)", &fitted),
    ]) {
        let mut chart = ChartBuilder::on(panel)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(30)
            .build_cartesian_2d(class_axis(), class_axis())?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("class i")
            .y_desc("class j")
            .x_labels(classes as usize)
            .y_labels(classes as usize)
            .draw()?;
        chart.draw_series(
            (1..=classes)
                .flat_map(|i| (1..=classes).map(move |j| (i, j)))
                .map(|(i, j)| {
                    use SegmentValue::Exact;
                    Rectangle::new(
                        [(Exact(i), Exact(j)), (Exact(i + 1), Exact(j + 1))],
                        heat(m[i as usize - 1][j as usize - 1], lo, hi).filled(),
                    )
                }),
        )?;
    }
    if hi > lo {
        let mut scale = ChartBuilder::on(&bar)
            .caption("m³/s", ("sans-serif", 13))
            .margin(10)
            .margin_top(40)
            .margin_bottom(40)
            .right_y_label_area_size(60)
            .build_cartesian_2d(0.0..1.0, log_axis(lo, hi))?;
        scale
            .configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_label_style(("sans-serif", 12))
            .y_label_formatter(&|v| format!("{v:.1e}"))
            .draw()?;
        let steps = 100;
        scale.draw_series((0..steps).map(|k| {
            let f = |k: usize| (lo.ln() + (hi.ln() - lo.ln()) * k as f64 / steps as f64).exp();
            Rectangle::new(
                [(0.0, f(k)), (1.0, f(k + 1))],
                heat(f(k).sqrt() * f(k + 1).sqrt(), lo, hi).filled(),
            )
        }))?;
    }
    Ok(())
}

/// The heat maps' colour for `v` on a logarithmic scale from `lo` (blue)
/// to `hi` (red); grey where there is no value.
fn heat(v: f64, lo: f64, hi: f64) -> RGBAColor {
    if v.is_finite() && v > 0.0 && hi > lo {
        let f = ((v.ln() - lo.ln()) / (hi.ln() - lo.ln())).clamp(0.0, 1.0);
        HSLColor(0.7 * (1.0 - f), 0.85, 0.5).to_rgba()
    } else {
        RGBAColor(220, 220, 220, 1.0)
    }
}

fn eta_over_time(d: &Data, area: &Plot) -> Result<()> {
    let t: Vec<f64> = d.kernels.iter().map(|k| k.t1_s).collect();
    let (x0, x1) = range(t.iter().copied());
    let vals = d.kernels.iter().flat_map(|k| {
        [
            k.eta_ci95.lo,
            k.eta_ci95.hi,
            k.eta_batch_ci95.lo,
            k.eta_batch_ci95.hi,
            k.eta_sliding_ci95.lo,
            k.eta_sliding_ci95.hi,
            k.eta_ls_per_s,
        ]
    });
    let truth = d.truth.as_ref().map(|t| t.eta_true_per_s);
    let (y0, y1) = range(vals.chain(truth).filter(|v| *v < f64::MAX / 2.0));
    let mut chart = ChartBuilder::on(area)
        .caption(
            "bed parameter η with its 95 % intervals (Poisson; batch means, grey)",
            ("sans-serif", 16),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc("η (1/s)")
        .draw()?;
    let band = |lo: Vec<(f64, f64)>, hi: Vec<(f64, f64)>| {
        let mut poly = lo;
        poly.extend(hi.into_iter().rev());
        poly
    };
    let k = &d.kernels;
    // the batch-means interval (window-to-window scatter) under the Poisson one
    chart
        .draw_series(std::iter::once(Polygon::new(
            band(
                k.iter().map(|k| (k.t1_s, k.eta_batch_ci95.lo)).collect(),
                k.iter().map(|k| (k.t1_s, k.eta_batch_ci95.hi)).collect(),
            ),
            BLACK.mix(0.08).filled(),
        )))?
        .label("95 %, batch means")
        .legend(|(x, y)| Rectangle::new([(x, y - 4), (x + 20, y + 4)], BLACK.mix(0.15).filled()));
    chart.draw_series(std::iter::once(Polygon::new(
        band(
            k.iter().map(|k| (k.t1_s, k.eta_ci95.lo)).collect(),
            k.iter().map(|k| (k.t1_s, k.eta_ci95.hi)).collect(),
        ),
        RED.mix(0.25).filled(),
    )))?;
    chart
        .draw_series(LineSeries::new(
            k.iter().map(|k| (k.t1_s, k.eta_per_s)),
            RED.stroke_width(2),
        ))?
        .label("ML, cumulative")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
    chart.draw_series(std::iter::once(Polygon::new(
        band(
            k.iter().map(|k| (k.t1_s, k.eta_sliding_ci95.lo)).collect(),
            k.iter().map(|k| (k.t1_s, k.eta_sliding_ci95.hi)).collect(),
        ),
        BLUE.mix(0.15).filled(),
    )))?;
    chart
        .draw_series(LineSeries::new(
            k.iter().map(|k| (k.t1_s, k.eta_sliding_per_s)),
            BLUE,
        ))?
        .label("ML, sliding window")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
    chart
        .draw_series(LineSeries::new(
            k.iter().map(|k| (k.t1_s, k.eta_ls_per_s)),
            GREEN.stroke_width(2),
        ))?
        .label("least squares [T5.6]")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], GREEN));
    if let Some(eta) = truth {
        // the well-mixed scene's own η, which every estimate is held to
        chart
            .draw_series(DashedLineSeries::new(
                [(x0, eta), (x1, eta)],
                8,
                5,
                BLACK.stroke_width(2),
            ))?
            .label(format!("true η = {eta} 1/s (the scene's)"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
    }
    legend(&mut chart)?;
    Ok(())
}

fn aggregation_rate(d: &Data, area: &Plot) -> Result<()> {
    let pts: Vec<(f64, f64)> = d
        .stats
        .iter()
        .filter(|w| w.t0_s >= d.run.aggregation_from_s)
        .map(|w| {
            (
                0.5 * (w.t0_s + w.t1_s),
                w.pairs.iter().map(|p| p.aggregations).sum::<u64>() as f64 / (w.t1_s - w.t0_s),
            )
        })
        .collect();
    let (x0, x1) = range(d.stats.iter().flat_map(|w| [w.t0_s, w.t1_s]));
    let (_, y1) = range(pts.iter().map(|p| p.1));
    let fits = d.kernels.last().filter(|k| !k.rate_fits.is_empty());
    let caption = if fits.is_some() {
        "aggregations per second and the study's fits [T6.2]".to_owned()
    } else {
        format!(
            "aggregations per second (no fits [T6.2]: they need {RATE_FIT_MIN_WINDOWS} windows with aggregation on, this run has {})",
            pts.len()
        )
    };
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d(x0..x1, 0.0..y1.max(1e-9) * 1.1)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc("aggregations / s")
        .draw()?;
    chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, BLACK.filled())))?;
    if let Some(k) = fits {
        for (n, (f, color)) in k
            .rate_fits
            .iter()
            .zip([RED, BLUE, GREEN, MAGENTA])
            .enumerate()
        {
            let chosen = n as u32 == k.rate_fit_chosen;
            let label = format!(
                "{}: rel. error {:.3}{}",
                f.rate,
                f.rel_err,
                if chosen { " (chosen, AICc)" } else { "" }
            );
            let line = (0..=100).map(|s| {
                let t = x0 + (x1 - x0) * s as f64 / 100.0;
                (t, f.rate.at(t))
            });
            chart
                .draw_series(LineSeries::new(
                    line,
                    color.stroke_width(if chosen { 3 } else { 1 }),
                ))?
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
        legend_at(&mut chart, SeriesLabelPosition::LowerLeft)?;
    }
    Ok(())
}

/// The window that ends nearest `t_s` and the macro snapshot at its end.
/// The window end nearest `t_s` among the micro side's windows and the
/// macro side's snapshots (which go on alone after an `until-converged`
/// stop), with what each side has there.
fn at_time(d: &Data, t_s: f64) -> Option<(f64, Option<&StatsWindow>, Option<&PsdSnapshot>)> {
    let t = d
        .stats
        .iter()
        .map(|w| w.t1_s)
        .chain(d.psd.iter().map(|p| p.t_s))
        .min_by(|a, b| (a - t_s).abs().total_cmp(&(b - t_s).abs()))?;
    let w = d.stats.iter().find(|w| (w.t1_s - t).abs() < 1e-9);
    let p = d.psd.iter().find(|p| (p.t_s - t).abs() < 1e-9);
    Some((t, w, p))
}

/// The last time the recording has a window or a snapshot for, s.
fn last_time(d: &Data) -> Option<f64> {
    d.stats
        .iter()
        .map(|w| w.t1_s)
        .chain(d.psd.iter().map(|p| p.t_s))
        .max_by(f64::total_cmp)
}

/// Class numbers at the start, at the chosen times (`report --at`) and at
/// the end: micro as dots, macro as lines.
fn distributions(d: &Data, area: &Plot) -> Result<()> {
    let (Some(first), Some(last_w)) = (d.stats.first(), d.stats.last()) else {
        return Ok(());
    };
    let mut times: Vec<f64> = d.at.clone();
    times.push(last_time(d).unwrap_or(last_w.t1_s));
    let mut picked: Vec<(f64, Option<&StatsWindow>, Option<&PsdSnapshot>)> =
        times.iter().filter_map(|&t| at_time(d, t)).collect();
    // a time asked for twice, or the end asked for with --at, is drawn once
    picked.sort_by(|a, b| a.0.total_cmp(&b.0));
    picked.dedup_by(|a, b| a.0 == b.0);
    let max_class = picked
        .iter()
        .flat_map(|(_, w, _)| w.iter().flat_map(|w| w.counts_t1.iter()))
        .chain(&last_w.counts_t1)
        .chain(&first.counts_t0)
        .map(|c| c.class)
        .max()
        .unwrap_or(1) as f64;
    let v0 = d.run.v0_m3;
    let y1 = first
        .counts_t0
        .iter()
        .map(|c| c.count as f64)
        .fold(1.0, f64::max)
        * 1.5;
    let shown: Vec<String> = picked.iter().map(|(t, _, _)| format!("{t}")).collect();
    let mut chart = ChartBuilder::on(area)
        .caption(
            format!(
                "class numbers at t = {} s and t = {} s",
                first.t0_s,
                shown.join(", ")
            ),
            ("sans-serif", 16),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d((0.8..max_class * 1.3).log_scale(), (1e-1..y1).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("class (volume / V0)")
        .y_desc("N")
        .draw()?;
    let series = |counts: &[schemas::messages::ClassCount]| -> Vec<(f64, f64)> {
        counts
            .iter()
            .map(|c| (c.class as f64, c.count as f64))
            .collect()
    };
    chart
        .draw_series(
            series(&first.counts_t0)
                .into_iter()
                .map(|p| Circle::new(p, 3, BLACK.filled())),
        )?
        .label("start")
        .legend(|(x, y)| Circle::new((x + 10, y), 3, BLACK.filled()));
    let palette = [
        RED,
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(255, 127, 14),
        BLUE,
    ];
    let n = picked.len();
    for (k, (t, w, p)) in picked.iter().enumerate() {
        // the end in red, the chosen times before it in the other colours
        let colour = if k + 1 == n {
            RED
        } else {
            palette[1 + k % (palette.len() - 1)]
        };
        let dots = w.map(|w| series(&w.counts_t1)).unwrap_or_default();
        chart
            .draw_series(
                dots.into_iter()
                    .map(|pt| Circle::new(pt, 2, colour.filled())),
            )?
            .label(if w.is_some() {
                format!("t = {t} s: micro (dots), macro (line)")
            } else {
                format!("t = {t} s: macro (line; the micro side had stopped)")
            })
            .legend(move |(x, y)| Circle::new((x + 10, y), 3, colour.filled()));
        if let Some(p) = p {
            let macro_pts: Vec<(f64, f64)> = p
                .pivots_m3
                .iter()
                .zip(&p.numbers)
                .map(|(x, n)| (x / v0, *n))
                .filter(|(c, n)| *c <= max_class * 1.2 && *n > 1e-3)
                .collect();
            chart.draw_series(LineSeries::new(macro_pts, colour.stroke_width(2)))?;
        }
    }
    legend_at(&mut chart, SeriesLabelPosition::LowerLeft)?;
    Ok(())
}

/// The micro side's moments at each window's end, with the variance of
/// each that its aggregations' Poisson noise gives: every merge of classes
/// i and j changes μ0 by −1, μ1 by 0 and μ2 by 2 x_i x_j, so, taking each
/// merge count as Poisson, var(μ_p(t)) = Σ over the merges so far of the
/// change squared.
fn micro_moments(stats: &[StatsWindow], v0: f64) -> Vec<(f64, [f64; 3], [f64; 3])> {
    let mut var = [0.0; 3];
    stats
        .iter()
        .map(|w| {
            let mut m = [0.0; 3];
            for c in &w.counts_t1 {
                let x = c.class as f64 * v0;
                m[0] += c.count as f64;
                m[1] += c.count as f64 * x;
                m[2] += c.count as f64 * x * x;
            }
            for merge in &w.merges {
                let (xi, xj) = (f64::from(merge.i) * v0, f64::from(merge.j) * v0);
                var[0] += 1.0;
                var[2] += (2.0 * xi * xj).powi(2);
            }
            (w.t1_s, m, var)
        })
        .collect()
}

fn moments(d: &Data, area: &Plot) -> Result<()> {
    let micro = micro_moments(&d.stats, d.run.v0_m3);
    let Some(&(_, m_start, var_start)) = micro.first() else {
        return Ok(());
    };
    let rel = |i: usize, v: f64| v / m_start[i];
    // the band is of what happened after the first window's end
    let band =
        |i: usize, var: &[f64; 3]| 2.0 * (var[i] - var_start[i]).max(0.0).sqrt() / m_start[i];
    let (x0, x1) = range(micro.iter().map(|p| p.0));
    let all = micro
        .iter()
        .flat_map(|(_, m, var)| {
            (0..3).flat_map(move |i| {
                [
                    m[i] / m_start[i] + band(i, var),
                    m[i] / m_start[i] - band(i, var),
                ]
            })
        })
        .chain(d.psd.iter().flat_map(|p| {
            [
                p.mu0 / m_start[0],
                p.mu1_m3 / m_start[1],
                p.mu2_m6 / m_start[2],
            ]
        }));
    let (y0, y1) = range(all);
    let mut chart = ChartBuilder::on(area)
        .caption(
            "moments μ0, μ1, μ2 (relative to the first window's end)",
            ("sans-serif", 16),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc("μ / μ(t_1)")
        .draw()?;
    for (i, color) in [RED, GREEN, BLUE].into_iter().enumerate() {
        chart
            .draw_series(
                micro
                    .iter()
                    .map(|(t, m, _)| Circle::new((*t, rel(i, m[i])), 3, color.filled())),
            )?
            .label(format!("μ{i} micro (dots, ±2σ Poisson), macro (line)"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        chart.draw_series(micro.iter().map(|(t, m, var)| {
            let (mid, b) = (rel(i, m[i]), band(i, var));
            ErrorBar::new_vertical(*t, mid - b, mid, mid + b, color.stroke_width(1), 6)
        }))?;
        let macro_line = d
            .psd
            .iter()
            .map(|p| (p.t_s, rel(i, [p.mu0, p.mu1_m3, p.mu2_m6][i])));
        chart.draw_series(LineSeries::new(macro_line, color))?;
    }
    legend_at(&mut chart, SeriesLabelPosition::UpperLeft)?;
    Ok(())
}

fn wall_times(d: &Data, area: &Plot) -> Result<()> {
    let micro: f64 = d.stats.iter().map(|w| w.wall_s).sum();
    let macro_s: f64 = d.psd.iter().map(|p| p.solver.wall_s).sum();
    let total: f64 = d
        .summary
        .get("wall_s")
        .and_then(|s| s.parse().ok())
        .unwrap_or(micro.max(macro_s));
    let bars = [
        ("micro-dpm (simulation)", micro),
        ("macro-pbe (solver)", macro_s),
        ("whole run (coupler)", total),
    ];
    let mut chart = ChartBuilder::on(area)
        .caption("wall time per process", ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(160)
        .build_cartesian_2d(0.0..total.max(1e-6) * 1.15, 0.0..bars.len() as f64)?;
    chart
        .configure_mesh()
        .disable_y_mesh()
        .y_label_formatter(&|y| {
            let i = y.floor() as usize;
            if (y - i as f64 - 0.5).abs() < 1e-9 {
                bars.get(i).map_or(String::new(), |b| b.0.to_owned())
            } else {
                String::new()
            }
        })
        .y_labels(2 * bars.len() + 1)
        .x_desc("s")
        .draw()?;
    chart.draw_series(bars.iter().enumerate().map(|(i, (_, v))| {
        Rectangle::new(
            [(0.0, i as f64 + 0.2), (*v, i as f64 + 0.8)],
            BLUE.mix(0.6).filled(),
        )
    }))?;
    Ok(())
}

/// Writes DIR/index.html and its figures.
pub fn report(recording: &Path, out: &Path, at: &[f64]) -> Result<()> {
    let mut d = load(recording)?;
    if let (Some(first), Some(last)) = (d.stats.first(), last_time(&d)) {
        for &t in at {
            if !(t.is_finite() && t >= first.t0_s && t <= last) {
                bail!(
                    "--at {t}: outside the recording's windows [{} s, {last} s]",
                    first.t0_s,
                );
            }
        }
    }
    d.at = at.to_vec();
    if d.stats.is_empty() {
        bail!(
            "{}: no statistics windows to report on",
            recording.display()
        );
    }
    font()?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let enduring = enduring_contacts(&d);
    if let Some(w) = &enduring {
        eprintln!("coupler report: warning: {w}");
    }
    type Figure = fn(&Data, &Plot) -> Result<()>;
    let figures: [(&str, &str, (u32, u32), Figure); 7] = [
        (
            "collision-surface.svg",
            "Collision frequency per class pair: measured (exposure-corrected counts, [docs/model.md §2.4]) beside the fitted shear kernel. Grey: no exposure.",
            (1000, 450),
            collision_surface,
        ),
        (
            "eta.svg",
            "η over time: cumulative and sliding Poisson ML with their exact 95 % bands, and the study's least squares.",
            (900, 450),
            eta_over_time,
        ),
        (
            "aggregation-rate.svg",
            "Successful aggregations per second, with the study's straight-line, quadratic and exponential fits.",
            (900, 450),
            aggregation_rate,
        ),
        (
            "efficiency.svg",
            "Merges per collision by the merged particle's volume (the pairs summed by i + j while aggregation was on), with their exact 95 % Poisson intervals, the power law fitted to them and the run's one K0.",
            (900, 450),
            efficiency_by_size,
        ),
        (
            "distributions.svg",
            "Class numbers: start, micro and macro at the chosen times (report --at; at the window end nearest each) and at the end.",
            (900, 450),
            distributions,
        ),
        (
            "moments.svg",
            "Moments over time, micro (dots) and macro (lines); the bars are ±2σ of the micro side's aggregation noise since the first window (each merge count taken as Poisson: a merge of classes i, j moves μ0 by −1 and μ2 by 2 x_i x_j).",
            (900, 450),
            moments,
        ),
        (
            "wall-time.svg",
            "Wall time spent by each process.",
            (900, 300),
            wall_times,
        ),
    ];
    let mut html = String::new();
    let k = d.kernels.last();
    let _ = write!(
        html,
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>{0} — fbagg report</title>\
<style>body{{font-family:sans-serif;max-width:1050px;margin:2em auto}} td,th{{padding:2px 10px;text-align:left}}</style></head><body>\
<h1>Run {0}: scene {1} ({2}, seed {3})</h1>",
        html_escape(&d.run.run_id),
        html_escape(&d.run.scene_name),
        html_escape(&d.run.model),
        d.run.seed
    );
    if let Some(k) = k {
        let _ = write!(
            html,
            "<table><tr><th>η (ML)</th><td>{:.5} 1/s, 95 % [{:.5}, {:.5}] (Poisson), [{:.5}, {:.5}] (batch means)</td></tr>\
<tr><th>η (least squares)</th><td>{:.5} 1/s, relative error {:.3}{}</td></tr>\
<tr><th>K0 fed (last window)</th><td>{} ({:?}), 95 % [{:.3e}, {:.3e}]</td></tr>\
<tr><th>collisions, aggregations</th><td>{}, {}</td></tr>{}{}{}{}</table>",
            k.eta_per_s,
            k.eta_ci95.lo,
            k.eta_ci95.hi,
            k.eta_batch_ci95.lo,
            k.eta_batch_ci95.hi,
            k.eta_ls_per_s,
            k.eta_ls_rel_err,
            if k.aggregations > 0 {
                " (over every pair seen, the classes merging made among them: the \
                 least squares weighs each pair alike, so their few collisions move it \
                 far more than the ML, which weighs by exposure; `coupler table` \
                 measures a scene with aggregation off, the collision kernel alone, \
                 and its η differs from this run's by that)"
            } else {
                ""
            },
            k.k0,
            k.k0.kind,
            k.k0_ci95.lo,
            k.k0_ci95.hi,
            k.collisions,
            k.aggregations,
            refusals_row(&d),
            size_law_row(&d),
            enduring.as_ref().map_or(String::new(), |w| format!(
                "<tr><th>warning: enduring contacts</th><td>{}</td></tr>",
                html_escape(w)
            )),
            d.truth.as_ref().map_or(String::new(), |t| format!(
                "<tr><th>set by the scene ([well_mixed])</th><td>η = {} 1/s (eta_true_per_s), \
                 K0 = p = {} (success_probability)</td></tr>",
                t.eta_true_per_s, t.success_probability
            ))
        );
    }
    for (file, caption, size, draw) in figures {
        let path = out.join(file);
        {
            let area = SVGBackend::new(&path, size).into_drawing_area();
            area.fill(&WHITE)?;
            draw(&d, &area).with_context(|| format!("drawing {file}"))?;
            area.present()?;
        }
        let _ = write!(
            html,
            "<figure><img src=\"{file}\" alt=\"{caption}\"><figcaption>{caption}</figcaption></figure>"
        );
    }
    html.push_str("</body></html>\n");
    std::fs::write(out.join("index.html"), html)
        .with_context(|| format!("writing {}/index.html", out.display()))?;
    Ok(())
}

/// Prints the differences of two recordings' PSD snapshots and kernels,
/// and plots them into `out/compare.svg`.
pub fn compare(a: &Path, b: &Path, out: &Path) -> Result<()> {
    let (da, db) = (load(a)?, load(b)?);
    font()?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let svg = out.join("compare.svg");
    {
        let root = SVGBackend::new(&svg, (1350, 420)).into_drawing_area();
        root.fill(&WHITE)?;
        let panels = root.split_evenly((1, 3));
        compare_moments(&da, &db, &panels[0])?;
        compare_differences(&da, &db, &panels[1])?;
        compare_eta(&da, &db, &panels[2])?;
        root.present()?;
    }
    let pairs = pairs_by_time(&da, &db);
    if pairs.is_empty() {
        anyhow::bail!(
            "{} and {} have no snapshot at a common time (A's end at {:?} s, B's at {:?} s): compare runs on the same window times",
            a.display(),
            b.display(),
            da.psd.iter().map(|p| p.t_s).take(4).collect::<Vec<_>>(),
            db.psd.iter().map(|p| p.t_s).take(4).collect::<Vec<_>>()
        );
    }
    if pairs.len() < da.psd.len().max(db.psd.len()) {
        eprintln!(
            "coupler: compared the {} snapshots at times both have; A has {} and B {} (their windows differ)",
            pairs.len(),
            da.psd.len(),
            db.psd.len()
        );
    }
    println!("window  t_s  mu0_a  mu0_b  rel_diff_mu0  rel_diff_mu2  eta_a  eta_b");
    let mut worst = [0.0f64; 2];
    for &(pa, pb) in &pairs {
        let r0 = (pb.mu0 - pa.mu0) / pa.mu0;
        let r2 = (pb.mu2_m6 - pa.mu2_m6) / pa.mu2_m6;
        worst[0] = worst[0].max(r0.abs());
        worst[1] = worst[1].max(r2.abs());
        let ea = da
            .kernels
            .iter()
            .find(|k| k.window == pa.window)
            .map_or(f64::NAN, |k| k.eta_per_s);
        let eb = db
            .kernels
            .iter()
            .find(|k| k.window == pb.window)
            .map_or(f64::NAN, |k| k.eta_per_s);
        println!(
            "{:>6} {:>5} {:.6e} {:.6e} {:+.3e} {:+.3e} {:.5} {:.5}",
            pa.window, pa.t_s, pa.mu0, pb.mu0, r0, r2, ea, eb
        );
    }
    println!(
        "largest relative difference over {} snapshots: mu0 {:.3e}, mu2 {:.3e} ({} vs {})",
        pairs.len(),
        worst[0],
        worst[1],
        da.psd.first().map_or("?", |p| p.solver.method.as_str()),
        db.psd.first().map_or("?", |p| p.solver.method.as_str())
    );
    println!("{}", svg.display());
    Ok(())
}

/// The snapshots of A and B taken at the same sim time (to 1e-9 s), in A's
/// order: recordings with other window lengths pair where they meet.
fn pairs_by_time<'a>(da: &'a Data, db: &'a Data) -> Vec<(&'a PsdSnapshot, &'a PsdSnapshot)> {
    da.psd
        .iter()
        .filter_map(|pa| {
            db.psd
                .iter()
                .find(|pb| (pb.t_s - pa.t_s).abs() <= 1e-9 * pa.t_s.abs().max(1.0))
                .map(|pb| (pa, pb))
        })
        .collect()
}

fn psd_moments(p: &PsdSnapshot) -> [f64; 3] {
    [p.mu0, p.mu1_m3, p.mu2_m6]
}

/// μ0 and μ2 of both recordings' macro snapshots over time, relative to A's first.
fn compare_moments(da: &Data, db: &Data, area: &Plot) -> Result<()> {
    let Some(first) = da.psd.first() else {
        return Ok(());
    };
    let m0 = psd_moments(first);
    let all = da.psd.iter().chain(&db.psd);
    let (x0, x1) = range(all.clone().map(|p| p.t_s));
    let (y0, y1) = range(all.flat_map(|p| {
        let m = psd_moments(p);
        [m[0] / m0[0], m[2] / m0[2]]
    }));
    let mut chart =
        chart_on(area, "μ0 and μ2: A (line), B (dots)").build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc("μ / μ_A(t_1)")
        .draw()?;
    for (i, colour) in [(0usize, RED), (2, BLUE)] {
        chart
            .draw_series(LineSeries::new(
                da.psd.iter().map(|p| (p.t_s, psd_moments(p)[i] / m0[i])),
                colour.stroke_width(2),
            ))?
            .label(format!("μ{i}"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
        chart.draw_series(
            db.psd
                .iter()
                .map(|p| Circle::new((p.t_s, psd_moments(p)[i] / m0[i]), 3, colour.filled())),
        )?;
    }
    legend(&mut chart)?;
    Ok(())
}

/// B/A − 1 of μ0, μ1, μ2 per snapshot, at the snapshots both have.
fn compare_differences(da: &Data, db: &Data, area: &Plot) -> Result<()> {
    let pairs = pairs_by_time(da, db);
    let rel = |pa: &PsdSnapshot, pb: &PsdSnapshot, i: usize| {
        let (a, b) = (psd_moments(pa)[i], psd_moments(pb)[i]);
        if a != 0.0 { b / a - 1.0 } else { 0.0 }
    };
    let (x0, x1) = range(pairs.iter().map(|(p, _)| p.t_s));
    let (y0, y1) = range(
        pairs
            .iter()
            .flat_map(|(a, b)| (0..3).map(move |i| rel(a, b, i)))
            .chain([0.0]),
    );
    let mut chart = ChartBuilder::on(area)
        .caption("relative difference B/A − 1", ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_label_formatter(&|v| format!("{v:.1e}"))
        .draw()?;
    for (i, colour) in [RED, GREEN, BLUE].into_iter().enumerate() {
        chart
            .draw_series(LineSeries::new(
                pairs.iter().map(|(a, b)| (a.t_s, rel(a, b, i))),
                colour.stroke_width(2),
            ))?
            .label(format!("μ{i}"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
    }
    legend(&mut chart)?;
    Ok(())
}

/// η fed to the macro side over time: A (line), B (dots).
fn compare_eta(da: &Data, db: &Data, area: &Plot) -> Result<()> {
    let all = da.kernels.iter().chain(&db.kernels);
    let (x0, x1) = range(all.clone().map(|k| k.t1_s));
    let (y0, y1) = range(all.map(|k| k.eta_per_s));
    let mut chart =
        chart_on(area, "η (ML): A (line), B (dots)").build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc("η (1/s)")
        .draw()?;
    chart
        .draw_series(LineSeries::new(
            da.kernels.iter().map(|k| (k.t1_s, k.eta_per_s)),
            BLACK.stroke_width(2),
        ))?
        .label("A")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    chart
        .draw_series(
            db.kernels
                .iter()
                .map(|k| Circle::new((k.t1_s, k.eta_per_s), 3, RED.filled())),
        )?
        .label("B")
        .legend(|(x, y)| Circle::new((x + 10, y), 3, RED.filled()));
    legend(&mut chart)?;
    Ok(())
}

/// Text for HTML: a scene name is the user's and may hold markup.
fn html_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

#[cfg(test)]
mod moment_tests {
    use schemas::messages::{ClassCount, Merge, StatsWindow};

    /// Two merges (1 + 1 and 1 + 2) in the second window: μ0's variance
    /// grows by 2, μ2's by (2 · 1 · 1)² + (2 · 1 · 2)² = 20 (in V0⁴), μ1's
    /// not at all; the moments are the counts'.
    #[test]
    fn the_poisson_band_adds_each_merges_change_squared() {
        let window = |w: u32, counts: &[(u32, u64)], merges: &[(u32, u32)]| StatsWindow {
            window: w,
            t0_s: f64::from(w),
            t1_s: f64::from(w + 1),
            counts_t0: vec![],
            merges: merges
                .iter()
                .map(|&(i, j)| Merge {
                    t_s: f64::from(w) + 0.5,
                    i,
                    j,
                })
                .collect(),
            pairs: vec![],
            counts_t1: counts
                .iter()
                .map(|&(class, count)| ClassCount { class, count })
                .collect(),
            bed_volume_m3: 1.0,
            mean_bed_height_m: 0.0,
            pressure_drop_pa: 0.0,
            events: 0,
            wall_s: 0.0,
            cpu_s: 0.0,
        };
        let stats = [
            window(0, &[(1, 10), (2, 5)], &[]),
            window(1, &[(1, 7), (2, 5), (3, 1)], &[(1, 1), (1, 2)]),
        ];
        let m = super::micro_moments(&stats, 1.0);
        assert_eq!(m[0].1, [15.0, 20.0, 30.0]);
        assert_eq!(m[1].1, [13.0, 20.0, 36.0]);
        assert_eq!(m[0].2, [0.0, 0.0, 0.0]);
        assert_eq!(m[1].2, [2.0, 0.0, 20.0]);
    }
}

#[cfg(test)]
mod escape_tests {
    #[test]
    fn markup_in_a_name_is_shown_not_run() {
        assert_eq!(
            super::html_escape("<script>alert('x&y')</script>"),
            "&lt;script&gt;alert(&#39;x&amp;y&#39;)&lt;/script&gt;"
        );
    }
}
