//! `micro-dpm snapshot`: run a bed scene (no bus) and write a PNG picture
//! of the bed at chosen times: the time, the front view by class, the
//! solids fraction through the depth, a legend and a scale bar
//! ([`micro_dpm::bed::snapshot_image`]).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use micro_dpm::bed::BedParams;
use micro_dpm::bed::snapshot_image::{BedBox, Caption, picture};
use schemas::scene::SceneSource;

/// The resolution when none is asked for: the bed at least 720 px tall, at
/// least 4 px per millimetre.
pub fn default_px_per_mm(height_m: f64) -> f64 {
    (720.0 / (height_m * 1000.0)).clamp(4.0, 100.0)
}

pub fn snapshot(
    scene: &Path,
    from: Option<&Path>,
    at: &[f64],
    out: &Path,
    px_per_mm: Option<f64>,
) -> Result<Vec<PathBuf>> {
    let source = SceneSource::load(Some(scene))?;
    let Some(params) = BedParams::from_scene(&source.scene) else {
        bail!(
            "{}: `micro-dpm snapshot` needs a bed scene (scene.model = \"pseudo3d-bed\" or \"bed3d\")",
            source.display_name()
        );
    };
    if let Some(t) = at.iter().find(|t| !(t.is_finite() && **t >= 0.0)) {
        bail!("--at {t}: times must be finite and ≥ 0 s");
    }
    let px_per_mm = px_per_mm.unwrap_or_else(|| default_px_per_mm(params.size.z));
    if !(px_per_mm.is_finite() && px_per_mm > 0.0 && px_per_mm <= 100.0) {
        bail!("--px-per-mm {px_per_mm}: must be in (0, 100]");
    }
    let font = schemas::chart::font_bytes().map_err(anyhow::Error::msg)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut times = at.to_vec();
    times.sort_by(f64::total_cmp);
    let mut bed = super::bed_start::start(&source, params, from)?;
    // to the ns, as `bench`: a checkpoint's time is not exact in f64
    if let Some(t) = times.first().filter(|&&t| t < bed.time_s() - 1e-9) {
        bail!(
            "--at {t}: before the checkpoint's bed (t = {} s); give times from {} s on",
            bed.time_s(),
            bed.time_s()
        );
    }
    let (bar, hook) = micro_dpm::bed::progress::bar(*times.last().unwrap_or(&0.0), false);
    bed.on_progress = Some(hook);
    let mut written = Vec::new();
    let aggregate_from = aggregation_on_s(&source.scene);
    let start_particles = bed.points().len();
    for t in times {
        // as a live run: no aggregation before the first window that
        // starts at or after `time.aggregation_from_s`, then in every one
        if bed.time_s() < aggregate_from {
            bed.advance_to(t.min(aggregate_from), false)
                .with_context(|| format!("running to t = {t} s"))?;
        }
        bed.advance_to(t, true)
            .with_context(|| format!("running to t = {t} s"))?;
        bed.snapshots.clear();
        let size = bed.params.size;
        let caption = Caption {
            scene: &source.scene.scene.name,
            time_s: bed.time_s(),
            classes: bed.params.initial_counts.len() as u32,
        };
        let bed_box = BedBox {
            width_m: size.x,
            depth_m: size.y,
            height_m: size.z,
        };
        let img = picture(
            &bed.points(),
            &bed.merged_flags(),
            bed_box,
            px_per_mm * 1000.0,
            caption,
            font,
        )
        .map_err(anyhow::Error::msg)
        .context("drawing the picture")?;
        let path = out.join(format!("bed-t{:07.3}s.png", bed.time_s()));
        write_png(&path, &img).with_context(|| format!("writing {}", path.display()))?;
        let n = bed.points().len();
        eprintln!(
            "micro-dpm: t = {} s: {n} particles ({} merges since the start{})",
            bed.time_s(),
            start_particles.saturating_sub(n),
            if bed.time_s() < aggregate_from {
                format!(
                    "; aggregation from {} s",
                    source.scene.time.aggregation_from_s
                )
            } else {
                String::new()
            }
        );
        written.push(path);
    }
    bar.finish_and_clear();
    Ok(written)
}

fn write_png(path: &Path, img: &micro_dpm::bed::snapshot_image::Image) -> Result<()> {
    let file = std::io::BufWriter::new(std::fs::File::create(path)?);
    let mut enc = png::Encoder::new(file, img.width, img.height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header()?;
    w.write_image_data(&img.rgb)?;
    w.finish()?;
    Ok(())
}

/// Where a live run of `scene` begins to aggregate: the start of the first
/// statistics window at or after `time.aggregation_from_s` (infinite when
/// none is before the end), s.
fn aggregation_on_s(scene: &schemas::scene::Scene) -> f64 {
    (0..scene.windows())
        .map(|k| scene.window_start_s(k))
        .find(|&t| t >= scene.time.aggregation_from_s)
        .unwrap_or(f64::INFINITY)
}
