//! `coupler compare A.mcap B.mcap`: the differences of two recordings.

use std::path::Path;

use anyhow::{Context, Result};
use plotters::prelude::*;
use schemas::messages::PsdSnapshot;

use super::plot::{Plot, chart_on, font, legend, range};
use super::recording::{Data, load};

/// Prints the differences of two recordings' PSD snapshots and kernels,
/// and plots them into `out/compare.svg`.
pub fn compare(a: &Path, b: &Path, out: &Path) -> Result<()> {
    let (da, db) = (load(a)?, load(b)?);
    font()?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let svg = out.join("compare.svg");
    {
        let root = SVGBackend::new(&svg, (1350, 450)).into_drawing_area();
        root.fill(&WHITE)?;
        // the figure names what A and B are
        let name = |p: &Path, d: &Data| {
            format!(
                "{} (scene {}, run {})",
                schemas::terminal::shown_path(p),
                d.run.scene_name,
                d.run.run_id
            )
        };
        let root = root.titled(
            &format!("A: {}    B: {}", name(a, &da), name(b, &db)),
            ("sans-serif", 14),
        )?;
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
pub(super) fn pairs_by_time<'a>(
    da: &'a Data,
    db: &'a Data,
) -> Vec<(&'a PsdSnapshot, &'a PsdSnapshot)> {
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

pub(super) fn psd_moments(p: &PsdSnapshot) -> [f64; 3] {
    [p.mu0, p.mu1_m3, p.mu2_m6]
}

/// μ0 and μ2 of both recordings' macro snapshots over time, relative to A's first.
pub(super) fn compare_moments(da: &Data, db: &Data, area: &Plot) -> Result<()> {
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
pub(super) fn compare_differences(da: &Data, db: &Data, area: &Plot) -> Result<()> {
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
    // identical runs differ by 0 everywhere: an axis of its own, said so
    let identical = pairs
        .iter()
        .all(|(a, b)| (0..3).all(|i| rel(a, b, i) == 0.0));
    let (y0, y1) = if identical { (-1e-9, 1e-9) } else { (y0, y1) };
    let caption = if identical {
        "relative difference B/A − 1: 0 at every time (identical)"
    } else {
        "relative difference B/A − 1"
    };
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 16))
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
pub(super) fn compare_eta(da: &Data, db: &Data, area: &Plot) -> Result<()> {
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
