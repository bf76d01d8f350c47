//! The collision figures: measured against fitted collision surface, η over time.

use anyhow::Result;
use plotters::prelude::*;

use coupler::estimators::eta_fit::shear_kernel_m3;

use super::plot::{Plot, heat, legend, log_axis, range};
use super::recording::Data;

/// Measured collision frequency K'_ij and fitted ηK_ij over the classes
/// present at the start (the pairs the study fits), as two heat maps.
pub(super) fn collision_surface(d: &Data, area: &Plot) -> Result<()> {
    let t = &d.tally;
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
            .caption("m³/s (log)", ("sans-serif", 13))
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
            .y_labels(12)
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

pub(super) fn eta_over_time(d: &Data, area: &Plot) -> Result<()> {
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
    // room on the right for the legend, so that it covers no data
    let x_room = x1 + 0.45 * (x1 - x0);
    let mut chart = ChartBuilder::on(area)
        .caption(
            "bed parameter η with its 95 % intervals (Poisson; batch means, grey)",
            ("sans-serif", 16),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d(x0..x_room, y0..y1)?;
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
