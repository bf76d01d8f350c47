//! A table scene's checkpoint: the micro side and the estimators of one
//! scene of `coupler table`, in `DIR/checkpoints/<scene>.ckpt`, written at
//! the scene's checkpoint boundaries (`time.checkpoint_every_s`) so that a
//! killed table loses at most one interval of each scene it was running.

use std::path::{Path, PathBuf};

use anyhow::Result;
use coupler::estimators::feed::Feeder;
use micro_dpm::Micro;
use schemas::checkpoint::{self, Header};
use schemas::messages::KernelUpdate;
use schemas::scene::SceneSource;

use super::TableArgs;

/// What a scene's run has reached.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct SceneState {
    pub micro: Micro,
    pub feeder: Feeder,
    /// The last window's estimates.
    pub update: Option<KernelUpdate>,
    /// Σ of the windows' mean bed heights, m.
    pub height_sum: f64,
    /// The windows' mean kinetic states, summed.
    pub kinetics: micro_dpm::bed::kinetic_state::KineticSums,
    pub windows_done: u32,
    /// Wall time spent on the scene so far, over all attempts, s.
    pub wall_s: f64,
}

/// Where a scene's checkpoint goes, and what it must match.
pub struct SceneCheckpoint {
    scene: String,
    path: PathBuf,
    /// The scene's text and the table's time options: a checkpoint of
    /// other times is another run.
    hash: u64,
    /// The scene's end, s, and where this attempt began (sim time, wall
    /// time so far): the pace the line at each checkpoint gives its ETA by.
    end_s: f64,
    begun: std::cell::Cell<(f64, f64)>,
}

impl SceneCheckpoint {
    pub fn new(out: &Path, source: &SceneSource, args: &TableArgs) -> Self {
        let name = &source.scene.scene.name;
        let key = format!("{}\n{:?}", source.text, args.time_options());
        SceneCheckpoint {
            scene: name.clone(),
            path: out.join(checkpoint::DIR_NAME).join(format!("{name}.ckpt")),
            hash: checkpoint::scene_hash(&key),
            end_s: args
                .times()
                .apply(source)
                .map_or(source.scene.time.end_s, |s| s.time.end_s),
            begun: std::cell::Cell::new((0.0, 0.0)),
        }
    }

    /// This attempt begins at `t_s` with `wall_s` of wall time spent on the
    /// scene before it.
    pub fn begin(&self, t_s: f64, wall_s: f64) {
        self.begun.set((t_s, wall_s));
    }

    /// "about N s left", at this attempt's pace so far.
    fn left(&self, t_s: f64, wall_s: f64) -> String {
        let (t0, w0) = self.begun.get();
        if t_s <= t0 || wall_s <= w0 {
            return String::new();
        }
        let left = (wall_s - w0) / (t_s - t0) * (self.end_s - t_s).max(0.0);
        format!(", about {left:.0} s left at this attempt's pace")
    }

    /// The scene's state from its checkpoint, if there is one. One of
    /// another scene text or other times is an error (it would be
    /// overwritten otherwise).
    pub fn read(&self) -> Result<Option<SceneState>> {
        if !self.path.is_file() {
            return Ok(None);
        }
        match checkpoint::read_file(&self.path, self.hash) {
            Ok(c) => Ok(Some(c.state)),
            Err(checkpoint::CheckpointError::Mismatch { path, .. }) => anyhow::bail!(
                "{}: a checkpoint of this scene with another scene text or other --statistics-from/--end/--window; run with the options it was started with, or remove it",
                path.display()
            ),
            Err(e) => Err(e.into()),
        }
    }

    /// Writes the state; a failure is said and the run goes on.
    pub fn write(&self, s: &SceneState) {
        let header = Header {
            format: checkpoint::FORMAT,
            process: "coupler table".into(),
            scene_hash: self.hash,
            windows_done: s.windows_done,
            t_s: s.micro.time_s(),
            published: Vec::new(),
        };
        let written = self
            .path
            .parent()
            .map_or(Ok(()), std::fs::create_dir_all)
            .map_err(anyhow::Error::from)
            .and_then(|()| Ok(checkpoint::write_file(&self.path, &header, s)?));
        match written {
            // a long scene says where it is at each checkpoint
            Ok(()) => eprintln!(
                "    {}: t = {:.2} of {} s, {} windows done ({:.0} s of wall time so far{}; checkpoint written)",
                self.scene,
                s.micro.time_s(),
                self.end_s,
                s.windows_done,
                s.wall_s,
                self.left(s.micro.time_s(), s.wall_s)
            ),
            Err(e) => eprintln!(
                "coupler table: checkpoint {} not written, the run goes on: {e}",
                self.path.display()
            ),
        }
    }

    /// The scene is done: its checkpoint goes.
    pub fn remove(&self) {
        let _ = std::fs::remove_file(&self.path);
    }
}
