//! The wall time each process spent.

use anyhow::Result;
use plotters::prelude::*;

use super::plot::Plot;
use super::recording::Data;

pub(super) fn wall_times(d: &Data, area: &Plot) -> Result<()> {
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
