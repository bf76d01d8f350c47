//! Wall time spent in each phase of the flow steps: the profile that
//! `micro-dpm bench` prints beside its speed figures.

use std::time::Instant;

/// Seconds of wall time per phase, summed over the steps run.
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone, Copy, Default, PartialEq)]
pub struct PhaseTimes {
    /// Gas at the particles, drag, and the velocity kick.
    pub kick_s: f64,
    /// Verlet neighbour list builds and their validity checks.
    pub list_build_s: f64,
    /// The step's first prediction of every particle's next event.
    pub prediction_s: f64,
    /// Processing events in time order (hard spheres) or the substeps
    /// (soft spheres).
    pub events_s: f64,
    /// Porosity of the moved particles.
    pub porosity_s: f64,
    /// The gas step (momentum and the pressure solve).
    pub gas_s: f64,
}

impl PhaseTimes {
    /// Phase names and seconds, in the order a step runs them.
    pub fn rows(&self) -> [(&'static str, f64); 6] {
        [
            ("kick", self.kick_s),
            ("list_build", self.list_build_s),
            ("prediction", self.prediction_s),
            ("events", self.events_s),
            ("porosity", self.porosity_s),
            ("gas", self.gas_s),
        ]
    }

    pub fn total_s(&self) -> f64 {
        self.rows().iter().map(|r| r.1).sum()
    }

    /// Adds the wall time since `since` to `field` and restarts the clock.
    pub fn lap(field: &mut f64, since: &mut Instant) {
        let now = Instant::now();
        *field += (now - *since).as_secs_f64();
        *since = now;
    }
}
