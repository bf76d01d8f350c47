//! The aggregation figures: merges per second with the study's fits, and
//! merges per collision by merged size.

use anyhow::Result;
use plotters::prelude::*;

use coupler::estimators::feed::RATE_FIT_MIN_WINDOWS;

use super::plot::{Plot, chart_on, legend_at, log_axis, range};
use super::recording::Data;
use super::summary::size_law;

pub(super) fn aggregation_rate(d: &Data, area: &Plot) -> Result<()> {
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
                "{}: relative residual {:.3}{}",
                f.rate,
                f.rel_err,
                if chosen { " (chosen, AICc)" } else { "" }
            );
            // over the windows the fits were made on: from where
            // aggregation begins, never before it
            let a0 = d.run.aggregation_from_s.clamp(x0, x1);
            let line = (0..=100).map(|s| {
                let t = a0 + (x1 - a0) * s as f64 / 100.0;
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

/// Merges per collision against the merged volume (log–log), with their
/// exact 95 % Poisson intervals, the fitted power law and the run's K0.
pub(super) fn efficiency_by_size(d: &Data, area: &Plot) -> Result<()> {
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
