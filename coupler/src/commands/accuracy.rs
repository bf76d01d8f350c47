//! `coupler accuracy`: speed against accuracy for the micro side. A long
//! reference run of a bed scene gives η_ref; each variant (the scene with a
//! few keys changed: flow step, contact model, run length, ...) is run and
//! timed, and its η compared with η_ref. Written: `accuracy.json` (one
//! object per run) and `accuracy.svg`, the relative difference |η/η_ref − 1|
//! and the relative half-width of η's batch-means interval against wall
//! time. A variant is worth its cost where its difference stays inside its
//! interval.
//!
//! A variant that fails (an inelastic collapse, a step too long for the
//! flow) is reported with its error in the JSON, and the others still run.
//!
//! Each run is `coupler table`'s measurement (micro side only, aggregation
//! off), so the statistics start and window are shared by all runs.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use plotters::prelude::*;
use schemas::scene::{Scene, SceneSource};

use crate::commands::table::{Row, TableArgs, measure};

pub struct AccuracyArgs {
    pub scene: PathBuf,
    pub out: PathBuf,
    pub statistics_from_s: Option<f64>,
    pub window_s: Option<f64>,
    /// End of the reference run, s.
    pub reference_end_s: f64,
    /// End of the variants unless they set `time.end_s`, s (default: the scene's).
    pub end_s: Option<f64>,
    /// Each a space-separated list of `key=value` edits (`key=` removes it).
    pub variants: Vec<String>,
}

/// One run of the chart.
#[derive(Debug, Clone)]
pub struct Point {
    pub label: String,
    pub row: Row,
    pub reference: bool,
    /// η/η_ref − 1.
    pub difference: f64,
    /// Half-width of the batch-means interval over η.
    pub half_width: f64,
}

/// The scene text with `edits` applied (`a.b=value`, value as TOML, or a
/// string if it does not parse; `a.b=` removes the key).
pub fn edit_scene(text: &str, edits: &str) -> Result<String> {
    let mut doc: toml::Table = text.parse().context("parsing the scene as TOML")?;
    for edit in edits.split_whitespace() {
        let Some((key, value)) = edit.split_once('=') else {
            bail!("variant edit {edit:?}: expected key=value, e.g. bed.flow_step_s=5e-5");
        };
        let path: Vec<&str> = key.split('.').collect();
        let (last, tables) = path.split_last().expect("split gives one part at least");
        let mut table = &mut doc;
        for t in tables {
            table = table
                .entry(t.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                .as_table_mut()
                .with_context(|| format!("variant edit {edit:?}: `{t}` is not a table"))?;
        }
        if value.is_empty() {
            table.remove(*last);
            continue;
        }
        let parsed: toml::Value = format!("v = {value}")
            .parse::<toml::Table>()
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(value.to_owned()));
        table.insert(last.to_string(), parsed);
    }
    toml::to_string(&doc).context("writing the edited scene")
}

fn source_with(base: &SceneSource, edits: &str) -> Result<SceneSource> {
    let text = edit_scene(&base.text, edits)?;
    let name = format!("{} [{edits}]", base.display_name());
    let scene = Scene::from_toml(&name, &text)?;
    Ok(SceneSource {
        path: base.path.clone(),
        text,
        scene,
    })
}

pub fn accuracy(args: AccuracyArgs) -> Result<()> {
    let base = SceneSource::load(Some(&args.scene))?;
    if !(args.reference_end_s.is_finite() && args.reference_end_s > 0.0) {
        bail!(
            "--reference-end {}: must be a time > 0 s",
            args.reference_end_s
        );
    }
    // every variant is checked before anything runs
    let variants: Vec<(String, SceneSource)> = args
        .variants
        .iter()
        .map(|v| Ok((v.clone(), source_with(&base, v)?)))
        .collect::<Result<_>>()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let times = |end: Option<f64>| TableArgs {
        scenes: Vec::new(),
        out: args.out.clone(),
        statistics_from_s: args.statistics_from_s,
        end_s: end,
        window_s: args.window_s,
        resume: false,
        jobs: 1,
        rows_only: false,
        checkpoints: false,
    };
    eprintln!(
        "coupler accuracy: reference run to {} s",
        args.reference_end_s
    );
    let reference =
        measure(&base, &times(Some(args.reference_end_s))).context("the reference run")?;
    let eta_ref = reference.eta_ml_per_s;
    eprintln!(
        "    η = {:.2} 1/s (batch means [{:.2}, {:.2}]), {} collisions, {:.1} s wall",
        reference.eta_ml_per_s,
        reference.eta_batch_lo,
        reference.eta_batch_hi,
        reference.collisions,
        reference.wall_s
    );
    let point = |label: String, row: Row, reference: bool| Point {
        difference: row.eta_ml_per_s / eta_ref - 1.0,
        half_width: 0.5 * (row.eta_batch_hi - row.eta_batch_lo) / row.eta_ml_per_s,
        label,
        row,
        reference,
    };
    let mut points = vec![point("reference".into(), reference, true)];
    let mut runs: Vec<(String, SceneSource, Option<f64>)> =
        vec![("base".into(), base.clone(), args.end_s)];
    for (label, source) in variants {
        let sets_end = label
            .split_whitespace()
            .any(|e| e.starts_with("time.end_s="));
        runs.push((label, source, if sets_end { None } else { args.end_s }));
    }
    let mut failed = Vec::new();
    for (label, source, end) in runs {
        eprintln!("coupler accuracy: {label} ...");
        // a base that ends where the reference does is the reference run
        // (a run is a pure function of its scene): not run twice
        let same_as_reference = label == "base" && end == Some(args.reference_end_s);
        // a variant that breaks (an inelastic collapse, a step too long)
        // is a result: it is reported and the others run
        let measured = if same_as_reference {
            Ok(points[0].row.clone())
        } else {
            measure(&source, &times(end))
        };
        let row = match measured {
            Ok(row) => row,
            Err(e) => {
                eprintln!("    failed: {e:#}");
                failed.push((label, format!("{e:#}")));
                continue;
            }
        };
        let p = point(label, row, false);
        eprintln!(
            "    η = {:.2} 1/s ({:+.2} % from the reference, interval ±{:.2} %), {:.1} s wall",
            p.row.eta_ml_per_s,
            100.0 * p.difference,
            100.0 * p.half_width,
            p.row.wall_s
        );
        points.push(p);
    }
    let json = args.out.join("accuracy.json");
    std::fs::write(&json, to_json(&points, &failed))
        .with_context(|| format!("writing {}", json.display()))?;
    let svg = args.out.join("accuracy.svg");
    plot(&points, &svg)?;
    println!("{}", json.display());
    println!("{}", svg.display());
    Ok(())
}

fn to_json(points: &[Point], failed: &[(String, String)]) -> String {
    let mut rows: Vec<serde_json::Value> = points
        .iter()
        .map(|p| {
            serde_json::json!({
                "label": p.label,
                "reference": p.reference,
                "statistics_from_s": p.row.statistics_from_s,
                "end_s": p.row.end_s,
                "wall_s": p.row.wall_s,
                "collisions": p.row.collisions,
                "eta_per_s": p.row.eta_ml_per_s,
                "eta_poisson_ci95": [p.row.eta_ml_lo, p.row.eta_ml_hi],
                "eta_batch_ci95": [p.row.eta_batch_lo, p.row.eta_batch_hi],
                "eta_ls_per_s": p.row.eta_ls_per_s,
                "relative_difference": p.difference,
                "relative_half_width": p.half_width,
            })
        })
        .collect();
    rows.extend(
        failed
            .iter()
            .map(|(label, error)| serde_json::json!({"label": label, "error": error})),
    );
    serde_json::to_string_pretty(&rows).expect("plain values serialize")
}

fn plot(points: &[Point], path: &Path) -> Result<()> {
    crate::commands::report::font()?;
    let root = SVGBackend::new(path, (720, 460)).into_drawing_area();
    root.fill(&WHITE)?;
    let (wmin, wmax) = points.iter().fold((f64::INFINITY, 0.0f64), |a, p| {
        (a.0.min(p.row.wall_s), a.1.max(p.row.wall_s))
    });
    let wmin = (wmin * 0.7).max(1e-2);
    let ymax = points
        .iter()
        .map(|p| 100.0 * p.difference.abs().max(p.half_width))
        .fold(0.0, f64::max)
        * 1.15
        + 1e-3;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "micro side: η's accuracy against wall time",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(38)
        .y_label_area_size(55)
        .build_cartesian_2d(
            crate::commands::report::log_axis(wmin, wmax * 4.0),
            0.0..ymax,
        )?;
    chart
        .configure_mesh()
        .light_line_style(RGBColor(238, 238, 238))
        .x_desc("wall time (s)")
        .y_desc("% of η_ref")
        .draw()?;
    let blue = RGBColor(31, 119, 180);
    let red = RGBColor(214, 39, 40);
    chart
        .draw_series(
            points
                .iter()
                .filter(|p| !p.reference)
                .map(|p| Circle::new((p.row.wall_s, 100.0 * p.difference.abs()), 5, red.filled())),
        )?
        .label("|η/η_ref − 1|")
        .legend(move |(x, y)| Circle::new((x + 9, y), 5, red.filled()));
    chart
        .draw_series(points.iter().map(|p| {
            TriangleMarker::new(
                (p.row.wall_s, 100.0 * p.half_width),
                6,
                blue.stroke_width(2),
            )
        }))?
        .label("95 % batch-means half-width / η")
        .legend(move |(x, y)| TriangleMarker::new((x + 9, y), 6, blue.stroke_width(2)));
    chart.draw_series(points.iter().map(|p| {
        // long edit lists are cut in the chart (the JSON has them whole)
        let label = if p.label.chars().count() > 34 {
            format!("{}…", p.label.chars().take(33).collect::<String>())
        } else {
            p.label.clone()
        };
        Text::new(
            label,
            (p.row.wall_s, 100.0 * p.difference.abs().max(p.half_width)),
            ("sans-serif", 11),
        )
    }))?;
    crate::commands::report::legend_at(&mut chart, SeriesLabelPosition::UpperRight)?;
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edits_set_add_and_remove_keys() {
        let text = "[bed]\nflow_step_s = 1e-4\n\n[contact]\nrestitution = 0.97\ntc_s = 1e-5\n";
        let out = edit_scene(
            text,
            "bed.flow_step_s=5e-5 contact.model=soft-sphere contact.tc_s= contact.spring_constant_n_per_m=5e5",
        )
        .unwrap();
        let doc: toml::Table = out.parse().unwrap();
        assert_eq!(doc["bed"]["flow_step_s"].as_float(), Some(5e-5));
        assert_eq!(doc["contact"]["model"].as_str(), Some("soft-sphere"));
        assert_eq!(
            doc["contact"]["spring_constant_n_per_m"].as_float(),
            Some(5e5)
        );
        assert!(doc["contact"].get("tc_s").is_none());
        assert_eq!(doc["contact"]["restitution"].as_float(), Some(0.97));
        assert!(edit_scene(text, "bed.flow_step_s").is_err());
        assert!(edit_scene(text, "bed.flow_step_s.x=1").is_err());
    }
}
