//! The population figures: class-number distributions and moments, micro
//! against macro.

use anyhow::Result;
use plotters::prelude::*;
use schemas::messages::{PsdSnapshot, StatsWindow};

use super::plot::{Plot, legend_at, log_axis, range};
use super::recording::{Data, at_time, last_time};

/// Class numbers at the start, at the chosen times (`report --at`) and at
/// the end: micro as dots, macro as lines.
pub(super) fn distributions(d: &Data, area: &Plot) -> Result<()> {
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
        // ticks at 1, 2, 5 per decade: plotters' own log ticks crowd
        // (a doubled "10.0", minor lines dense enough to read as a band)
        .build_cartesian_2d(log_axis(0.8, max_class * 1.3), log_axis(1e-1, y1))?;
    chart
        .configure_mesh()
        .x_desc("class (volume / V0)")
        .y_desc("N")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| {
            if *v >= 1.0 {
                format!("{v:.0}")
            } else {
                format!("{v:.1}")
            }
        })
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
pub(super) fn micro_moments(stats: &[StatsWindow], v0: f64) -> Vec<(f64, [f64; 3], [f64; 3])> {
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

pub(super) fn moments(d: &Data, area: &Plot) -> Result<()> {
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
