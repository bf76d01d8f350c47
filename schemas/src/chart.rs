//! The font the programs' charts are drawn with (plotters needs one to lay
//! out text): DejaVu Sans from Debian's fonts-dejavu-core, or the TrueType
//! file named by `FBAGG_FONT`.

/// Where the font is looked for when `FBAGG_FONT` is not set.
pub const DEFAULT_FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// The font's bytes, read once and kept for the life of the process.
pub fn font_bytes() -> Result<&'static [u8], String> {
    static FONT: std::sync::OnceLock<Result<&'static [u8], String>> = std::sync::OnceLock::new();
    FONT.get_or_init(|| {
        let path = std::env::var("FBAGG_FONT").unwrap_or_else(|_| DEFAULT_FONT.into());
        std::fs::read(&path)
            .map(|b| &*Box::leak(b.into_boxed_slice()))
            .map_err(|e| format!("reading the chart font {path}: {e} (install fonts-dejavu-core, or point FBAGG_FONT at a .ttf)"))
    })
    .clone()
}

/// The numbers 1, 2, 5 × 10^k that lie in `lo..=hi` (`lo` > 0): a log
/// axis's key points (plotters' own log axis labels only powers of ten, so
/// a range within one decade had one label or none).
pub fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    if !(lo > 0.0 && hi >= lo && hi.is_finite()) {
        return Vec::new();
    }
    let mut ticks = Vec::new();
    let mut decade = 10f64.powi(lo.log10().floor() as i32);
    while decade <= hi {
        for m in [1.0, 2.0, 5.0] {
            let t = m * decade;
            // tolerate the rounding of the power of ten
            if t >= lo * (1.0 - 1e-12) && t <= hi * (1.0 + 1e-12) {
                ticks.push(t);
            }
        }
        decade *= 10.0;
    }
    ticks
}

/// [`log_ticks`], or the powers of ten alone where 1, 2, 5 would give more
/// than `most` labels (a wide axis, where they would crowd).
pub fn log_ticks_at_most(lo: f64, hi: f64, most: usize) -> Vec<f64> {
    let all = log_ticks(lo, hi);
    if all.len() <= most {
        return all;
    }
    all.into_iter()
        .filter(|t| {
            let k = t.log10();
            (k - k.round()).abs() < 1e-9
        })
        .collect()
}

/// A log axis's label: `2e-3`, `1e0`, `5e2` (the mantissa rounded to the
/// 1, 2, 5 it is).
pub fn log_label(v: f64) -> String {
    if !(v > 0.0 && v.is_finite()) {
        return String::new();
    }
    let k = (v.log10() + 1e-9).floor() as i32;
    let m = (v / 10f64.powi(k)).round();
    format!("{m}e{k}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_ticks_label_a_range_within_one_decade() {
        // the well-mixed policies chart: 1.1 s to 10.2 s of wall
        assert_eq!(log_ticks(1.1, 10.2), vec![2.0, 5.0, 10.0]);
        assert_eq!(log_ticks(900.0, 7000.0), vec![1000.0, 2000.0, 5000.0]);
        assert_eq!(log_ticks(0.05, 2.0), vec![0.05, 0.1, 0.2, 0.5, 1.0, 2.0]);
        assert!(log_ticks(3.0, 4.0).is_empty());
        assert!(log_ticks(0.0, 4.0).is_empty());
    }

    #[test]
    fn a_wide_axis_keeps_the_powers_of_ten() {
        // 1e-5 to 1e-2: ten labels of 1, 2, 5; four of them powers of ten
        assert_eq!(log_ticks(1e-5, 1e-2).len(), 10);
        let wide = log_ticks_at_most(1e-5, 1e-2, 8);
        assert_eq!(wide.len(), 4);
        assert!(
            (wide[0] - 1e-5).abs() < 1e-20 && (wide[3] - 1e-2).abs() < 1e-17,
            "{wide:?}"
        );
        assert_eq!(log_ticks_at_most(1e-3, 1e-1, 8).len(), 7);
    }

    #[test]
    fn log_labels_name_the_mantissa_and_the_power() {
        assert_eq!(log_label(2e-3), "2e-3");
        assert_eq!(log_label(1e-3), "1e-3");
        assert_eq!(log_label(5.0), "5e0");
        assert_eq!(log_label(1e2), "1e2");
        assert_eq!(log_label(0.1 * 3.0 / 3.0), "1e-1");
        assert_eq!(log_label(0.0), "");
    }
}
