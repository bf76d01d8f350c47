//! A bed scene's start for the commands that run a bed without the bus
//! (`bench`, `snapshot`): placed afresh, or read from a run's checkpoint.

use std::path::Path;

use anyhow::{Context, Result, bail};
use micro_dpm::Micro;
use micro_dpm::bed::{Bed, BedParams};
use schemas::checkpoint::{self, decode_state};
use schemas::scene::SceneSource;

/// The scene's bed: placed afresh, or read from `from` (a run folder, its
/// checkpoints folder, a boundary, or a checkpoint file), which must hold
/// the bed the scene sets up.
pub fn start(source: &SceneSource, params: BedParams, from: Option<&Path>) -> Result<Bed> {
    let Some(from) = from else {
        return Bed::new(params).context("setting up the bed");
    };
    let bed = read_bed(from)?;
    if bed.params != params {
        bail!(
            "{}: the checkpoint's bed is not the one {} sets up (another scene, or the scene was edited); give the scene the run was made with (a run folder's scene.toml)",
            from.display(),
            source.display_name()
        );
    }
    Ok(bed)
}

/// The bed of a checkpoint: a live run's micro-dpm checkpoint (its
/// folders, or micro.ckpt) or a `coupler table` scene's, read once.
fn read_bed(from: &Path) -> Result<Bed> {
    let file = if from.is_dir() {
        let (_, boundary) = checkpoint::resolve(from)?;
        boundary.join(checkpoint::file_name(schemas::topics::Process::Micro))
    } else {
        from.to_owned()
    };
    /// A table scene's state starts with its micro side (postcard reads
    /// fields in order and leaves the rest).
    #[derive(serde::Deserialize)]
    struct TableScene {
        micro: Micro,
    }
    let micro = checkpoint::read_file_any_scene(&file, |header, bytes| match header.process.as_str() {
        "micro-dpm" => decode_state::<Micro>(bytes),
        "coupler table" => decode_state::<TableScene>(bytes).map(|t| t.micro),
        other => Err(format!(
            "a checkpoint of {other}, not of a bed; give micro-dpm's (micro.ckpt) or a `coupler table` scene's"
        )),
    })?
    .state;
    match micro {
        Micro::Bed(bed) => Ok(*bed),
        Micro::WellMixed(_) => bail!(
            "{}: a checkpoint of a well-mixed scene, not of a bed",
            file.display()
        ),
    }
}
