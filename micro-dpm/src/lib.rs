//! micro-dpm: the micro side of the co-simulation. It simulates particles,
//! counts collisions and aggregations between volume size classes, and
//! publishes them as statistics windows.
//!
//! * [`well_mixed`]: the well-mixed scene, an exact Marcus–Lushnikov sample
//!   (no geometry, no gas).
//! * [`fenwick`]: weighted class sampling in O(log K).
//! * [`collision`]: the hard-sphere three-parameter collision model [T3.15–T3.29].
//!
//! The bus loop is in the binary (`src/run.rs`); this library does no I/O.

pub mod bed;
pub mod collision;
pub mod coupling;
pub mod drag;
pub mod event_driven;
pub mod fenwick;
pub mod hard_sphere_step;
pub mod gas;
pub mod kinetic_theory;
pub mod placement;
pub mod pressure_solve;
pub mod shear_box;
pub mod well_mixed;

use schemas::scene::{MicroModel, Scene};
use well_mixed::WellMixedParams;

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
            })
        }
        MicroModel::Pseudo3dBed => None,
    }
}
