//! `coupler report RUN.mcap --out DIR`: an HTML page with SVG figures of a
//! recording, and `coupler compare A.mcap B.mcap`: the differences of two.

mod aggregation;
mod collisions;
mod compare;
mod plot;
mod populations;
mod recording;
mod summary;
mod wall_times;

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result, bail};
use plotters::prelude::*;

use self::aggregation::{aggregation_rate, efficiency_by_size};
use self::collisions::{collision_surface, eta_over_time};
pub use self::compare::compare;
use self::plot::Plot;
pub(crate) use self::plot::{TAB10, chart_on, font, legend_at, log_axis};
use self::populations::{distributions, moments};
use self::recording::{Data, enduring_contacts, last_time, load};
use self::summary::page_head;
use self::wall_times::wall_times;

/// One figure of the report: its file, its caption and how to draw it.
struct Figure {
    file: &'static str,
    caption: &'static str,
    size_px: (u32, u32),
    draw: fn(&Data, &Plot) -> Result<()>,
}

/// The report's figures, in page order.
const FIGURES: [Figure; 7] = [
    Figure {
        file: "collision-surface.svg",
        caption: "Collision frequency per class pair: measured (exposure-corrected counts; the model document, docs/model.md, section 2.4) beside the fitted shear kernel. Grey: no exposure.",
        size_px: (1000, 450),
        draw: collision_surface,
    },
    Figure {
        file: "eta.svg",
        caption: "η over time: cumulative and sliding Poisson ML with their exact 95 % bands, and the study's least squares.",
        size_px: (900, 450),
        draw: eta_over_time,
    },
    Figure {
        file: "aggregation-rate.svg",
        caption: "Successful aggregations per second, with the study's straight-line, quadratic and exponential fits.",
        size_px: (900, 450),
        draw: aggregation_rate,
    },
    Figure {
        file: "efficiency.svg",
        caption: "Merges per collision by the merged particle's volume (the pairs summed by i + j while aggregation was on), with their exact 95 % Poisson intervals, the power law fitted to them and the run's one K0.",
        size_px: (900, 450),
        draw: efficiency_by_size,
    },
    Figure {
        file: "distributions.svg",
        caption: "Class numbers: start, micro and macro at the chosen times (report --at; at the window end nearest each) and at the end.",
        size_px: (900, 450),
        draw: distributions,
    },
    Figure {
        file: "moments.svg",
        caption: "Moments over time, micro (dots) and macro (lines); the bars are ±2σ of the micro side's aggregation noise since the first window (each merge count taken as Poisson: a merge of classes i, j moves μ0 by −1 and μ2 by 2 x_i x_j).",
        size_px: (900, 450),
        draw: moments,
    },
    Figure {
        file: "wall-time.svg",
        caption: "Wall time spent by each process.",
        size_px: (900, 300),
        draw: wall_times,
    },
];

/// Writes DIR/index.html and its figures.
pub fn report(recording: &Path, out: &Path, at: &[f64]) -> Result<()> {
    let mut d = load(recording)?;
    check_times(&d, at)?;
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
    let mut html = page_head(&d, enduring.as_deref());
    for figure in &FIGURES {
        // a failure names the file and, for a write, the disk's free space
        let path = out.join(figure.file);
        draw_figure(&d, out, figure).with_context(|| {
            format!(
                "writing {}{}",
                path.display(),
                schemas::disk_space_note(&path)
            )
        })?;
        let (file, caption) = (figure.file, figure.caption);
        let _ = write!(
            html,
            "<figure><img src=\"{file}\" alt=\"{caption}\"><figcaption>{caption}</figcaption></figure>"
        );
    }
    html.push_str("</body></html>\n");
    let index = out.join("index.html");
    std::fs::write(&index, html).with_context(|| {
        format!(
            "writing {}{}",
            index.display(),
            schemas::disk_space_note(&index)
        )
    })?;
    Ok(())
}

/// Each `--at` time must fall within the recording's windows.
fn check_times(d: &Data, at: &[f64]) -> Result<()> {
    if let (Some(first), Some(last)) = (d.stats.first(), last_time(d)) {
        for &t in at {
            if !(t.is_finite() && t >= first.t0_s && t <= last) {
                bail!(
                    "--at {t}: outside the recording's windows [{} s, {last} s]",
                    first.t0_s,
                );
            }
        }
    }
    Ok(())
}

/// Draws one figure into OUT/its file.
fn draw_figure(d: &Data, out: &Path, figure: &Figure) -> Result<()> {
    let path = out.join(figure.file);
    let area = SVGBackend::new(&path, figure.size_px).into_drawing_area();
    area.fill(&WHITE)?;
    (figure.draw)(d, &area).with_context(|| format!("drawing {}", figure.file))?;
    area.present()?;
    Ok(())
}
