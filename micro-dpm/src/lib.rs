//! micro-dpm: the micro side of the co-simulation. It simulates particles,
//! counts collisions and aggregations between volume size classes, and
//! publishes them as statistics windows.
//!
//! * [`well_mixed`]: the well-mixed scene, an exact Marcus–Lushnikov sample
//!   (no geometry, no gas), with its class sampler.
//! * [`bed`]: the fluidized beds (pseudo-3D and 3D): flow step, collisions,
//!   gas, drag, neighbour lists.
//! * [`collision`]: the hard-sphere three-parameter collision model [T3.15–T3.29],
//!   shared by the beds and the theory boxes.
//! * [`theory`]: the shear box and the granular gas against exact theory.
//! * [`study_scenes`]: the study's scene files.
//!
//! The commands (the bus loop among them) are in the binary
//! (`src/commands/`); this library does no I/O.

pub mod bed;
pub mod collision;
pub mod study_scenes;
pub mod theory;
pub mod well_mixed;

use schemas::messages::{BedGeometry, ClassCount, StatsWindow};
use schemas::scene::{MicroModel, Scene};
use well_mixed::{WellMixed, WellMixedParams};

/// The micro model of a scene, ready to run.
pub fn well_mixed_params(scene: &Scene) -> Option<WellMixedParams> {
    match scene.scene.model {
        MicroModel::WellMixed => {
            let w = scene.well_mixed.as_ref()?;
            Some(WellMixedParams {
                v0_m3: scene.v0_m3(),
                volume_m3: w.volume_m3,
                eta_per_s: w.eta_true_per_s,
                success_probability: w.success_probability,
                initial_counts: scene.particles.initial_counts.clone(),
                seed: scene.scene.seed,
                collision_power: w.collision_power,
            })
        }
        MicroModel::Pseudo3dBed | MicroModel::Bed3d => None,
    }
}

/// Class numbers from a table indexed by class (index 0 unused), classes
/// with count > 0 ascending: what windows carry.
pub fn class_counts(counts: &[u64]) -> Vec<ClassCount> {
    counts
        .iter()
        .enumerate()
        .filter(|&(_, &n)| n > 0)
        .map(|(k, &n)| ClassCount {
            class: k as u32,
            count: n,
        })
        .collect()
}

/// Either micro model, behind the one interface the bus loop needs.
#[derive(serde::Serialize, serde::Deserialize)]
pub enum Micro {
    WellMixed(Box<WellMixed>),
    Bed(Box<bed::Bed>),
}

impl Micro {
    /// Sets up the scene's micro model (placing a bed's particles).
    pub fn from_scene(scene: &Scene) -> Result<Self, bed::BedError> {
        if let Some(p) = well_mixed_params(scene) {
            return Ok(Micro::WellMixed(Box::new(WellMixed::new(p))));
        }
        let p = bed::BedParams::from_scene(scene).ok_or(bed::BedError::NotABed)?;
        Ok(Micro::Bed(Box::new(bed::Bed::new(p)?)))
    }

    pub fn time_s(&self) -> f64 {
        match self {
            Micro::WellMixed(m) => m.time_s(),
            Micro::Bed(b) => b.time_s(),
        }
    }

    pub fn class_counts(&self) -> Vec<ClassCount> {
        match self {
            Micro::WellMixed(m) => m.class_counts(),
            Micro::Bed(b) => b.class_counts(),
        }
    }

    pub fn geometry(&self) -> BedGeometry {
        match self {
            Micro::WellMixed(m) => {
                let side = m.volume_m3().cbrt();
                BedGeometry {
                    width_m: side,
                    depth_m: side,
                    height_m: side,
                }
            }
            Micro::Bed(b) => BedGeometry {
                width_m: b.params.size.x,
                depth_m: b.params.size.y,
                height_m: b.params.size.z,
            },
        }
    }

    /// Simulates up to `t_s` without statistics (no aggregation).
    /// The bed, if this is one.
    pub fn bed_mut(&mut self) -> Option<&mut bed::Bed> {
        match self {
            Micro::Bed(b) => Some(b),
            Micro::WellMixed(_) => None,
        }
    }

    pub fn warm_up(&mut self, t_s: f64) -> Result<(), bed::BedError> {
        self.warm_up_checked(t_s, &mut bed::never)
    }

    /// [`Micro::warm_up`], asking `check` as the run goes (a stop is
    /// [`bed::BedError::Stopped`]).
    pub fn warm_up_checked(
        &mut self,
        t_s: f64,
        check: bed::StopCheck,
    ) -> Result<(), bed::BedError> {
        match self {
            Micro::WellMixed(m) => m
                .run_window_checked(u32::MAX, t_s, false, check)
                .map(|_| ())
                .map_err(|(t_s, reason)| bed::BedError::Stopped { t_s, reason }),
            Micro::Bed(b) => b.advance_to_checked(t_s, false, check),
        }
    }

    pub fn run_window(
        &mut self,
        window: u32,
        t1_s: f64,
        aggregate: bool,
    ) -> Result<StatsWindow, bed::BedError> {
        self.run_window_checked(window, t1_s, aggregate, &mut bed::never)
    }

    /// [`Micro::run_window`], asking `check` as the window goes.
    pub fn run_window_checked(
        &mut self,
        window: u32,
        t1_s: f64,
        aggregate: bool,
        check: bed::StopCheck,
    ) -> Result<StatsWindow, bed::BedError> {
        match self {
            Micro::WellMixed(m) => m
                .run_window_checked(window, t1_s, aggregate, check)
                .map_err(|(t_s, reason)| bed::BedError::Stopped { t_s, reason }),
            Micro::Bed(b) => b.run_window_checked(window, t1_s, aggregate, check),
        }
    }
}
