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
