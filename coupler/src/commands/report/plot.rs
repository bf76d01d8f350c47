//! Plotting helpers shared by the report's figures and the other commands'.

use anyhow::Result;
use plotters::prelude::*;

pub(super) type Plot<'a> = DrawingArea<SVGBackend<'a>, plotters::coord::Shift>;

/// The tab10 palette, in its order: one colour a series.
pub(crate) const TAB10: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

pub(crate) fn font() -> Result<()> {
    let bytes = schemas::chart::font_bytes().map_err(anyhow::Error::msg)?;
    plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
        .map_err(|_| anyhow::anyhow!("the chart font is not a usable TrueType font"))
}

/// The legend box every figure uses.
pub(super) fn legend<'a, CT: plotters::coord::CoordTranslate>(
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

pub(super) fn range(v: impl Iterator<Item = f64>) -> (f64, f64) {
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

/// The heat maps' colour for `v` on a logarithmic scale from `lo` to `hi`
/// in viridis (perceptually uniform, dark purple to yellow, readable in
/// grey and by the colour-blind); light grey where there is no value.
pub(super) fn heat(v: f64, lo: f64, hi: f64) -> RGBAColor {
    if v.is_finite() && v > 0.0 && hi > lo {
        let f = ((v.ln() - lo.ln()) / (hi.ln() - lo.ln())).clamp(0.0, 1.0);
        ViridisRGB::get_color(f as f32).to_rgba()
    } else {
        RGBAColor(220, 220, 220, 1.0)
    }
}
