//! The table's figures: η against the number of classes (a panel per
//! bed and N0, a line per criterion: the study's figure) and η against
//! the particles' total volume (each N0 by its own mark).

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use anyhow::Result;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use schemas::scene::MicroModel;

use super::Row;

/// Ten distinguishable colours (the tab10 palette): the study's table has
/// nine criteria (four, and the shifted-volume series), each its own.
const COLOURS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
];

fn criteria(rows: &[Row]) -> Vec<String> {
    let set: BTreeSet<&str> = rows.iter().map(|r| r.criterion.as_str()).collect();
    set.into_iter().map(String::from).collect()
}

/// The η axis over `rows`, padded by 8 %; (0, 1) for no rows.
fn eta_range(rows: &[&Row]) -> (f64, f64) {
    if rows.is_empty() {
        return (0.0, 1.0);
    }
    let lo = rows
        .iter()
        .map(|r| r.eta_batch_lo.min(r.eta_ml_lo))
        .fold(f64::INFINITY, f64::min);
    let hi = rows
        .iter()
        .map(|r| r.eta_batch_hi.max(r.eta_ml_hi))
        .fold(0.0, f64::max);
    let pad = 0.08 * (hi - lo).max(1e-9 * hi.abs().max(1.0));
    ((lo - pad).max(0.0), hi + pad)
}

/// The bed of a row's scene (`beds`: scene name → bed), "" if unknown.
fn bed_of(beds: &BTreeMap<String, &'static str>, r: &Row) -> &'static str {
    beds.get(&r.scene).copied().unwrap_or("")
}

/// The bed a scene's model runs, as the figures' panels name it.
pub(super) fn bed_label(model: MicroModel) -> &'static str {
    match model {
        MicroModel::Bed3d => "3D bed",
        MicroModel::Pseudo3dBed => "pseudo-3D",
        MicroModel::WellMixed => "well-mixed",
    }
}

/// η (ML, batch-means bars) against the number of classes: a panel per bed
/// (`beds`: scene name → bed) and N0, a line per criterion [the study's
/// figure].
pub(super) fn plot_vs_classes(
    rows: &[Row],
    beds: &BTreeMap<String, &'static str>,
    path: &Path,
) -> Result<()> {
    crate::commands::report::font()?;
    let bed_of = |r: &Row| bed_of(beds, r);
    let n0s: BTreeSet<(&str, u64)> = rows.iter().map(|r| (bed_of(r), r.n0)).collect();
    let panels = n0s.len().max(1);
    let crits = criteria(rows);
    let width = 420 * panels as u32;
    // the key, and a line saying what the marks are
    let key_h = key_height(crits.len(), width) + 36;
    let root = SVGBackend::new(path, (width, 400 + key_h)).into_drawing_area();
    root.fill(&WHITE)?;
    let (plots, key) = root.split_vertically(400);
    let areas = plots.split_evenly((1, panels));
    for (area, (bed, n0)) in areas.iter().zip(&n0s) {
        let mine: Vec<&Row> = rows
            .iter()
            .filter(|r| r.n0 == *n0 && bed_of(r) == *bed)
            .collect();
        let (lo, hi) = eta_range(&mine);
        let (cmin, cmax) = mine.iter().fold((usize::MAX, 0), |a, r| {
            (a.0.min(r.classes), a.1.max(r.classes))
        });
        let mut chart = ChartBuilder::on(area)
            .caption(format!("{bed}, N0 = {n0}"), ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d((cmin as f64 - 1.0)..(cmax as f64 + 1.0), lo..hi)?;
        chart
            .configure_mesh()
            .light_line_style(RGBColor(238, 238, 238))
            // a tick at every whole number of classes, and none between
            .x_labels(cmax - cmin + 3)
            .x_label_formatter(&|v| {
                if (v - v.round()).abs() < 1e-9 {
                    format!("{v:.0}")
                } else {
                    String::new()
                }
            })
            .x_desc("number of classes I")
            .y_desc("η (1/s)")
            .draw()?;
        for (c, crit) in crits.iter().enumerate() {
            let colour = COLOURS[c % COLOURS.len()];
            let mut pts: Vec<&Row> = mine
                .iter()
                .copied()
                .filter(|r| &r.criterion == crit)
                .collect();
            pts.sort_by_key(|r| r.classes);
            if pts.is_empty() {
                continue;
            }
            // a small offset per criterion keeps the bars apart
            let dx = (c as f64 - 0.5 * (crits.len() as f64 - 1.0)) * 0.12;
            chart.draw_series(LineSeries::new(
                pts.iter().map(|r| (r.classes as f64 + dx, r.eta_ml_per_s)),
                colour.stroke_width(2),
            ))?;
            chart.draw_series(pts.iter().map(|r| {
                ErrorBar::new_vertical(
                    r.classes as f64 + dx,
                    r.eta_batch_lo,
                    r.eta_ml_per_s,
                    r.eta_batch_hi,
                    colour.filled(),
                    6,
                )
            }))?;
        }
    }
    draw_key(&key, &crits, Swatch::Line)?;
    let (_, key_px) = key.dim_in_pixel();
    for (k, line) in [
        "points: the Poisson ML η; bars: its batch-means 95 % interval;",
        "each criterion a little to one side of its I, so the bars stay apart",
    ]
    .iter()
    .enumerate()
    {
        key.draw(&Text::new(
            *line,
            (20, key_px as i32 - 34 + 16 * k as i32),
            ("sans-serif", 12).into_font(),
        ))?;
    }
    root.present()?;
    Ok(())
}

/// How a criterion is marked in the key: by its line (η against classes)
/// or its point (η against volume).
#[derive(Clone, Copy)]
enum Swatch {
    Line,
    Point,
}

/// One key entry's width, px: a swatch and the longest criterion name.
const KEY_ENTRY_PX: u32 = 210;

/// The height of the key strip below a figure `width` px wide.
fn key_height(entries: usize, width: u32) -> u32 {
    let per_row = (width.saturating_sub(20) / KEY_ENTRY_PX).max(1) as usize;
    16 + 20 * entries.div_ceil(per_row) as u32
}

/// The criteria's key, in a strip of its own below the panels so that it
/// covers no data (inside a panel it hid the shifted series' points).
fn draw_key(
    area: &DrawingArea<SVGBackend, plotters::coord::Shift>,
    crits: &[String],
    swatch: Swatch,
) -> Result<()> {
    let (width, _) = area.dim_in_pixel();
    let per_row = (width.saturating_sub(20) / KEY_ENTRY_PX).max(1) as usize;
    let font = ("sans-serif", 13).into_font();
    for (c, crit) in crits.iter().enumerate() {
        let colour = COLOURS[c % COLOURS.len()];
        let x = 20 + (c % per_row) as i32 * KEY_ENTRY_PX as i32;
        let y = 10 + (c / per_row) as i32 * 20;
        match swatch {
            Swatch::Line => area.draw(&PathElement::new(
                vec![(x, y), (x + 22, y)],
                colour.stroke_width(2),
            ))?,
            Swatch::Point => area.draw(&Circle::new((x + 11, y), 4, colour.filled()))?,
        }
        area.draw(&Text::new(crit.clone(), (x + 28, y - 7), font.clone()))?;
    }
    Ok(())
}

/// The marks that tell a row's bed and N0 apart in η against volume, when
/// the rows hold more than one (a hollow shape around each point).
#[derive(Clone, Copy)]
enum GroupMark {
    Ring,
    Triangle,
    Square,
    Cross,
    Diamond,
}

const GROUP_MARKS: [GroupMark; 5] = [
    GroupMark::Ring,
    GroupMark::Triangle,
    GroupMark::Square,
    GroupMark::Cross,
    GroupMark::Diamond,
];

impl GroupMark {
    /// The mark's outline, pixel offsets from its centre (one path each,
    /// hollow, so the criterion's coloured point shows through).
    fn outline(self) -> Vec<(i32, i32)> {
        match self {
            GroupMark::Ring => (0..=20)
                .map(|k| {
                    let a = std::f64::consts::TAU * k as f64 / 20.0;
                    (
                        (7.0 * a.cos()).round() as i32,
                        (7.0 * a.sin()).round() as i32,
                    )
                })
                .collect(),
            GroupMark::Triangle => vec![(0, -9), (8, 5), (-8, 5), (0, -9)],
            GroupMark::Square => vec![(-6, -6), (6, -6), (6, 6), (-6, 6), (-6, -6)],
            GroupMark::Cross => vec![(-6, -6), (6, 6), (0, 0), (6, -6), (-6, 6)],
            GroupMark::Diamond => vec![(0, -8), (8, 0), (0, 8), (-8, 0), (0, -8)],
        }
    }
}

/// Above this ratio of the largest solids volume to the smallest the
/// volume axis is logarithmic: on a linear one every row below 1/30 of the
/// largest would sit within ~15 px of the axis, one blot (the 3D bed holds
/// ~16 times the pseudo-3D bed's solids; the pseudo-3D catalogue alone
/// spans 11 times and keeps its linear axis).
const LOG_VOLUME_SPAN: f64 = 30.0;

/// The (bed, N0) groups of `rows`, in order, each with its key label: the
/// N0 alone when every row runs one bed, "bed, N0 = …" otherwise.
fn volume_groups<'a>(
    rows: &[Row],
    bed_of: &dyn Fn(&Row) -> &'a str,
) -> Vec<((&'a str, u64), String)> {
    let groups: BTreeSet<(&str, u64)> = rows.iter().map(|r| (bed_of(r), r.n0)).collect();
    let one_bed = groups.iter().map(|g| g.0).collect::<BTreeSet<_>>().len() <= 1;
    groups
        .into_iter()
        .map(|(bed, n0)| {
            let label = if one_bed {
                format!("N0 = {n0}")
            } else {
                format!("{bed}, N0 = {n0}")
            };
            ((bed, n0), label)
        })
        .collect()
}

/// η against the particles' total volume, coloured by criterion; with rows
/// of several beds or N0 (`beds`: scene name → bed), each (bed, N0) marked
/// by its own shape (keyed below); the volume axis logarithmic when the
/// rows span more than [`LOG_VOLUME_SPAN`].
pub(super) fn plot_vs_volume(
    rows: &[Row],
    beds: &BTreeMap<String, &'static str>,
    path: &Path,
) -> Result<()> {
    crate::commands::report::font()?;
    let bed_of = |r: &Row| bed_of(beds, r);
    let crits = criteria(rows);
    let groups = volume_groups(rows, &bed_of);
    let marked = groups.len() > 1;
    // a key entry wide enough for its label, as many to a row as fit
    let entry_px = if groups.iter().any(|g| g.1.contains(',')) {
        200
    } else {
        130
    };
    let per_row = (540 / entry_px).max(1);
    let group_key_h = if marked {
        24 * groups.len().div_ceil(per_row) as u32
    } else {
        0
    };
    let key_h = key_height(crits.len(), 560) + group_key_h;
    let root = SVGBackend::new(path, (560, 420 + key_h)).into_drawing_area();
    root.fill(&WHITE)?;
    let (plot, key) = root.split_vertically(420);
    let all: Vec<&Row> = rows.iter().collect();
    let (lo, hi) = eta_range(&all);
    let volumes = || rows.iter().map(|r| r.solids_volume_m3 * 1e6);
    let vmax = volumes().fold(0.0, f64::max);
    let vmin = volumes().filter(|v| *v > 0.0).fold(f64::INFINITY, f64::min);
    let marks: Vec<(GroupMark, Vec<(f64, f64)>)> = if marked {
        groups
            .iter()
            .enumerate()
            .map(|(k, (group, _))| {
                let pts = rows
                    .iter()
                    .filter(|r| (bed_of(r), r.n0) == *group)
                    .map(|r| (r.solids_volume_m3 * 1e6, r.eta_ml_per_s))
                    .collect();
                (GROUP_MARKS[k % GROUP_MARKS.len()], pts)
            })
            .collect()
    } else {
        Vec::new()
    };
    let builder = || {
        let mut b = ChartBuilder::on(&plot);
        b.caption("η against the particles' total volume", ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55);
        b
    };
    if vmin.is_finite() && vmax / vmin > LOG_VOLUME_SPAN {
        let chart = builder().build_cartesian_2d((vmin / 1.3..vmax * 1.3).log_scale(), lo..hi)?;
        draw_volume_points(
            chart,
            "total particle volume (cm³, log scale)",
            rows,
            &crits,
            &marks,
        )?;
    } else {
        let chart = builder().build_cartesian_2d(0.0..vmax * 1.1 + 1e-12, lo..hi)?;
        draw_volume_points(chart, "total particle volume (cm³)", rows, &crits, &marks)?;
    }
    let (key_crits, key_groups) = key.split_vertically(key_h - group_key_h);
    draw_key(&key_crits, &crits, Swatch::Point)?;
    if marked {
        let font = ("sans-serif", 13).into_font();
        for (k, (_, label)) in groups.iter().enumerate() {
            let x = 20 + (k % per_row) as i32 * entry_px as i32;
            let y = 8 + (k / per_row) as i32 * 24;
            let mark = GROUP_MARKS[k % GROUP_MARKS.len()].outline();
            key_groups.draw(
                &(EmptyElement::at((x + 11, y)) + PathElement::new(mark, BLACK.stroke_width(1))),
            )?;
            key_groups.draw(&Text::new(label.clone(), (x + 28, y - 7), font.clone()))?;
        }
    }
    root.present()?;
    Ok(())
}

/// The volume figure's mesh, its bars (a colour per criterion) and the
/// group marks, on a linear or a logarithmic volume axis.
fn draw_volume_points<X>(
    mut chart: ChartContext<'_, SVGBackend<'_>, Cartesian2d<X, RangedCoordf64>>,
    x_desc: &str,
    rows: &[Row],
    crits: &[String],
    marks: &[(GroupMark, Vec<(f64, f64)>)],
) -> Result<()>
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    chart
        .configure_mesh()
        .light_line_style(RGBColor(238, 238, 238))
        .x_desc(x_desc)
        .y_desc("η (1/s)")
        .draw()?;
    for (c, crit) in crits.iter().enumerate() {
        let colour = COLOURS[c % COLOURS.len()];
        let pts: Vec<&Row> = rows.iter().filter(|r| &r.criterion == crit).collect();
        chart.draw_series(pts.iter().map(|r| {
            ErrorBar::new_vertical(
                r.solids_volume_m3 * 1e6,
                r.eta_batch_lo,
                r.eta_ml_per_s,
                r.eta_batch_hi,
                colour.filled(),
                6,
            )
        }))?;
    }
    for (mark, pts) in marks {
        chart.draw_series(pts.iter().map(|&p| {
            EmptyElement::at(p) + PathElement::new(mark.outline(), BLACK.stroke_width(1))
        }))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::commands::table::criterion_of;

    /// With no rows the η axis still has a finite range (an infinite one
    /// kept plotters' tick search running without end).
    #[test]
    fn the_eta_axis_of_no_rows_is_finite() {
        let (lo, hi) = eta_range(&[]);
        assert!(lo.is_finite() && hi.is_finite() && lo < hi, "{lo} {hi}");
    }

    fn row(scene: &str, n0: u64, eta: f64) -> Row {
        Row {
            scene: scene.into(),
            n0,
            classes: 5,
            criterion: criterion_of(scene),
            solids_volume_m3: 1e-5 * n0 as f64 / 5000.0,
            statistics_from_s: 5.0,
            end_s: 15.0,
            windows: 10,
            collisions: 1000,
            eta_ml_per_s: eta,
            eta_ml_lo: eta - 1.0,
            eta_ml_hi: eta + 1.0,
            eta_batch_lo: eta - 10.0,
            eta_batch_hi: eta + 10.0,
            eta_ls_per_s: eta,
            eta_ls_rel_err: 0.1,
            mean_bed_height_m: 0.05,
            wall_s: 1.0,
            kinetics: None,
        }
    }

    /// η against volume marks each N0 by a shape of its own, keyed, when
    /// the rows hold more than one N0, and draws no N0 key for one N0.
    #[test]
    fn the_volume_figure_tells_the_n0_apart() {
        let dir = std::env::temp_dir().join(format!("coupler-n0-marks-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let one = dir.join("one.svg");
        let three = dir.join("three.svg");
        let a = row("pseudo3d-n5000-i5-equal-number", 5000, 140.0);
        let b = row("pseudo3d-n10000-i5-equal-number", 10000, 260.0);
        let c = row("pseudo3d-n15000-i5-equal-number", 15000, 400.0);
        let beds = BTreeMap::new();
        plot_vs_volume(std::slice::from_ref(&a), &beds, &one).unwrap();
        plot_vs_volume(&[a, b, c], &beds, &three).unwrap();
        let one = std::fs::read_to_string(&one).unwrap();
        let three = std::fs::read_to_string(&three).unwrap();
        assert!(!one.contains("N0 = "), "one N0 needs no N0 key");
        for n0 in ["N0 = 5000", "N0 = 10000", "N0 = 15000"] {
            assert!(three.contains(n0), "{n0} missing from the key");
        }
        assert!(
            !three.contains("log scale"),
            "a 3x span keeps a linear axis"
        );
        assert_eq!(marks(&one), 0, "one N0 needs no marks");
        // three marks on the points and three in the key
        assert_eq!(marks(&three), 6, "one mark per row and per key entry");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The marks on the points and in the key of an SVG figure: paths of
    /// four or more points (axes, ticks and bars are two-point lines).
    fn marks(svg: &str) -> usize {
        svg.split("<polyline")
            .skip(1)
            .filter(|e| {
                let pts = e
                    .split("points=\"")
                    .nth(1)
                    .and_then(|p| p.split('"').next());
                pts.is_some_and(|p| p.split_whitespace().count() >= 4)
            })
            .count()
    }

    /// Rows of two beds at one N0 are told apart by bed in the key, and a
    /// volume span above LOG_VOLUME_SPAN (the 3D bed's solids beside the
    /// pseudo-3D bed's) puts the volume on a logarithmic axis.
    #[test]
    fn the_volume_figure_tells_the_beds_apart() {
        let dir = std::env::temp_dir().join(format!("coupler-bed-marks-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("beds.svg");
        let flat = row("pseudo3d-n15000-i5-equal-number", 15000, 400.0);
        let mut deep = row("bed3d-n15000-i5-equal-number", 15000, 500.0);
        deep.solids_volume_m3 = 40.0 * flat.solids_volume_m3;
        let beds: BTreeMap<String, &'static str> = [
            (flat.scene.clone(), bed_label(MicroModel::Pseudo3dBed)),
            (deep.scene.clone(), bed_label(MicroModel::Bed3d)),
        ]
        .into();
        plot_vs_volume(&[flat, deep], &beds, &path).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        for label in ["3D bed, N0 = 15000", "pseudo-3D, N0 = 15000"] {
            assert!(svg.contains(label), "{label} missing from the key");
        }
        assert_eq!(marks(&svg), 4, "one mark per row and per key entry");
        assert!(svg.contains("log scale"), "a 40x span wants a log axis");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
