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
                eprintln!(
                    "    failed: {}",
                    schemas::terminal::message(&format!("{e:#}"))
                );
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
    plot(
        &points.iter().map(Drawn::of).collect::<Vec<_>>(),
        &failed,
        &svg,
    )?;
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

/// What the chart draws of a run: from a [`Point`], or from a line of
/// `accuracy.json` when the chart is drawn again.
#[derive(Debug, Clone, PartialEq)]
pub struct Drawn {
    pub label: String,
    pub reference: bool,
    pub wall_s: f64,
    /// |η/η_ref − 1| and the interval's half-width over η, both as fractions.
    pub difference: f64,
    pub half_width: f64,
}

impl Drawn {
    fn of(p: &Point) -> Drawn {
        Drawn {
            label: p.label.clone(),
            reference: p.reference,
            wall_s: p.row.wall_s,
            difference: p.difference,
            half_width: p.half_width,
        }
    }
}

/// A failed run: its label and its error.
pub type Failure = (String, String);

/// The runs and failures of an `accuracy.json`.
pub fn read_json(text: &str, path: &Path) -> Result<(Vec<Drawn>, Vec<Failure>)> {
    let rows: Vec<serde_json::Value> = serde_json::from_str(text).with_context(|| {
        format!(
            "{}: not the JSON array `coupler accuracy` writes",
            path.display()
        )
    })?;
    let (mut drawn, mut failed) = (Vec::new(), Vec::new());
    for (k, r) in rows.iter().enumerate() {
        let missing = |key: &str| {
            anyhow::anyhow!(
                "{} entry {}: no `{key}`; give an accuracy.json written by `coupler accuracy`",
                path.display(),
                k + 1
            )
        };
        let label = r["label"]
            .as_str()
            .ok_or_else(|| missing("label"))?
            .to_owned();
        if let Some(error) = r["error"].as_str() {
            failed.push((label, error.to_owned()));
            continue;
        }
        let num = |key: &str| r[key].as_f64().ok_or_else(|| missing(key));
        drawn.push(Drawn {
            label,
            reference: r["reference"]
                .as_bool()
                .ok_or_else(|| missing("reference"))?,
            wall_s: num("wall_s")?,
            difference: num("relative_difference")?,
            half_width: num("relative_half_width")?,
        });
    }
    if drawn.is_empty() {
        bail!("{}: no runs to draw", path.display());
    }
    Ok((drawn, failed))
}

/// Draws `accuracy.svg` again from an `accuracy.json`, into `out`.
pub fn redraw(json: &Path, out: &Path) -> Result<PathBuf> {
    let text =
        std::fs::read_to_string(json).with_context(|| format!("reading {}", json.display()))?;
    let (drawn, failed) = read_json(&text, json)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let svg = out.join("accuracy.svg");
    plot(&drawn, &failed, &svg)?;
    Ok(svg)
}

/// A key's text in lines of at most `width` characters, broken at spaces
/// (a word longer than a line stays whole).
fn wrap(text: &str, width: usize) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    for word in text.split_whitespace() {
        match lines.last_mut() {
            Some(line) if line.chars().count() + 1 + word.chars().count() <= width => {
                line.push(' ');
                line.push_str(word);
            }
            _ => lines.push(word.to_owned()),
        }
    }
    if lines.is_empty() {
        lines.push(String::new());
    }
    lines
}

/// The run's mark in the chart and the key: R for the reference, then 1, 2, …
fn marks(drawn: &[Drawn]) -> Vec<String> {
    let mut n = 0;
    drawn
        .iter()
        .map(|d| {
            if d.reference {
                "R".to_owned()
            } else {
                n += 1;
                n.to_string()
            }
        })
        .collect()
}

fn plot(drawn: &[Drawn], failed: &[(String, String)], path: &Path) -> Result<()> {
    crate::commands::report::font()?;
    let root = SVGBackend::new(path, (1000, 480)).into_drawing_area();
    root.fill(&WHITE)?;
    let (left, key) = root.split_horizontally(660);
    let (wmin, wmax) = drawn.iter().fold((f64::INFINITY, 0.0f64), |a, d| {
        (a.0.min(d.wall_s), a.1.max(d.wall_s))
    });
    let wmin = (wmin * 0.7).max(1e-2);
    let ymax = drawn
        .iter()
        .map(|d| 100.0 * d.difference.abs().max(d.half_width))
        .fold(0.0, f64::max)
        * 1.15
        + 1e-3;
    let mut chart = ChartBuilder::on(&left)
        .caption(
            "micro side: η's accuracy against wall time",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(38)
        .y_label_area_size(55)
        .build_cartesian_2d(
            crate::commands::report::log_axis(wmin, wmax * 1.6),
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
    let grey = RGBColor(170, 170, 170);
    // a run's two marks joined, so that they read as one run
    chart.draw_series(drawn.iter().map(|d| {
        PathElement::new(
            vec![
                (d.wall_s, 100.0 * d.difference.abs()),
                (d.wall_s, 100.0 * d.half_width),
            ],
            grey.stroke_width(1),
        )
    }))?;
    chart
        .draw_series(
            drawn
                .iter()
                .filter(|d| !d.reference)
                .map(|d| Circle::new((d.wall_s, 100.0 * d.difference.abs()), 5, red.filled())),
        )?
        .label("|η/η_ref − 1|")
        .legend(move |(x, y)| Circle::new((x + 9, y), 5, red.filled()));
    chart
        .draw_series(drawn.iter().map(|d| {
            TriangleMarker::new((d.wall_s, 100.0 * d.half_width), 6, blue.stroke_width(2))
        }))?
        .label("95 % batch-means half-width / η")
        .legend(move |(x, y)| TriangleMarker::new((x + 9, y), 6, blue.stroke_width(2)));
    let marks = marks(drawn);
    chart.draw_series(drawn.iter().zip(&marks).map(|(d, mark)| {
        // the mark beside the higher of the run's two points
        let top = (d.wall_s, 100.0 * d.difference.abs().max(d.half_width));
        EmptyElement::at(top)
            + Text::new(
                mark.clone(),
                (8, -14),
                ("sans-serif", 13).into_font().color(&BLACK),
            )
    }))?;
    crate::commands::report::legend_at(&mut chart, SeriesLabelPosition::UpperRight)?;
    // the key: each mark's run, whole
    let font = ("sans-serif", 12).into_font();
    let mut y = 44;
    key.draw(&Text::new(
        "runs (scene edits)",
        (6, 20),
        ("sans-serif", 14).into_font(),
    ))?;
    for (d, mark) in drawn.iter().zip(&marks) {
        let what = if d.reference {
            "the reference run (η_ref)".to_owned()
        } else {
            d.label.clone()
        };
        key.draw(&Text::new(mark.clone(), (6, y), font.clone()))?;
        for line in wrap(&what, 44) {
            key.draw(&Text::new(line, (28, y), font.clone()))?;
            y += 16;
        }
        y += 3;
    }
    for (label, _) in failed {
        key.draw(&Text::new("✗", (6, y), font.clone().color(&red)))?;
        for line in wrap(
            &format!("{label}: failed (its error is in accuracy.json)"),
            44,
        ) {
            key.draw(&Text::new(line, (28, y), font.clone()))?;
            y += 16;
        }
        y += 3;
    }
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

    #[test]
    fn the_key_wraps_at_spaces_and_numbers_the_runs() {
        assert_eq!(wrap("a bb ccc", 4), ["a bb", "ccc"]);
        assert_eq!(
            wrap("contact.model=soft-sphere contact.tc_s=", 20),
            ["contact.model=soft-sphere", "contact.tc_s="]
        );
        let d = |label: &str, reference: bool| Drawn {
            label: label.into(),
            reference,
            wall_s: 1.0,
            difference: 0.0,
            half_width: 0.1,
        };
        assert_eq!(
            marks(&[d("reference", true), d("base", false), d("x=1", false)]),
            ["R", "1", "2"]
        );
    }
}
