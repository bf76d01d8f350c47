//! `micro-dpm snapshot`: run a bed scene (no bus) and write PNG front
//! views of the bed at chosen times.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use micro_dpm::bed::snapshot_image::front_view;
use micro_dpm::bed::{Bed, BedParams};
use schemas::scene::SceneSource;

pub fn snapshot(scene: &Path, at: &[f64], out: &Path, px_per_mm: f64) -> Result<Vec<PathBuf>> {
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
    if !(px_per_mm.is_finite() && px_per_mm > 0.0 && px_per_mm <= 100.0) {
        bail!("--px-per-mm {px_per_mm}: must be in (0, 100]");
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut times = at.to_vec();
    times.sort_by(f64::total_cmp);
    let mut bed = Bed::new(params).context("setting up the bed")?;
    let (bar, hook) = micro_dpm::bed::progress::bar(*times.last().unwrap_or(&0.0), false);
    bed.on_progress = Some(hook);
    let mut written = Vec::new();
    for t in times {
        bed.advance_to(t, false)
            .with_context(|| format!("running to t = {t} s"))?;
        bed.snapshots.clear();
        let size = bed.params.size;
        let classes = bed.params.initial_counts.len() as u32;
        let img = front_view(&bed.points(), size.x, size.z, px_per_mm * 1000.0, classes);
        let path = out.join(format!("bed-t{:07.3}s.png", bed.time_s()));
        write_png(&path, &img).with_context(|| format!("writing {}", path.display()))?;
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
