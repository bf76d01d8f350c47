//! What the coupler feeds the macro solver for each window.
//!
//! The choice (issue: "a documented choice"): for window k the kernel uses η
//! fitted on all windows up to and including k (Poisson ML, cumulative from
//! the statistics start), and K0 constant over the window at the cumulative
//! efficiency since aggregation started; K0 = 0 before aggregation starts.

use schemas::messages::{K0Model, KernelUpdate, StatsWindow};

use crate::efficiency::{Efficiency, fit_efficiency};
use crate::eta_fit::{EtaFit, fit_eta};
use crate::tally::Tally;

/// The online estimator: feed it windows in order.
#[derive(Debug, Clone)]
pub struct Feeder {
    v0_m3: f64,
    aggregation_from_s: f64,
    tally: Tally,
}

/// The estimates after a window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimates {
    pub eta: EtaFit,
    pub efficiency: Efficiency,
}

impl Feeder {
    pub fn new(v0_m3: f64, aggregation_from_s: f64) -> Self {
        Feeder {
            v0_m3,
            aggregation_from_s,
            tally: Tally::default(),
        }
    }

    pub fn tally(&self) -> &Tally {
        &self.tally
    }

    /// Takes window `w` and returns the kernel update for its interval.
    pub fn window(&mut self, w: &StatsWindow) -> (KernelUpdate, Estimates) {
        let on = w.t0_s >= self.aggregation_from_s;
        self.tally.add(w, on);
        let eta = fit_eta(&self.tally, self.v0_m3);
        let efficiency = fit_efficiency(&self.tally, &eta, self.v0_m3);
        let k0 = if on {
            K0Model::constant(efficiency.k0)
        } else {
            K0Model::ZERO
        };
        let update = KernelUpdate {
            window: w.window,
            t0_s: w.t0_s,
            t1_s: w.t1_s,
            eta_per_s: eta.ml_per_s,
            eta_ci95: eta.ml_ci95,
            eta_ls_per_s: eta.ls_per_s,
            eta_ls_rel_err: eta.ls_rel_err,
            collisions: eta.collisions,
            k0,
            k0_ci95: efficiency.ci95,
            aggregations: efficiency.aggregations,
            bed_volume_m3: w.bed_volume_m3,
        };
        (update, Estimates { eta, efficiency })
    }
}
