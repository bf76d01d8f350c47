//! The aggregation efficiency K0 [T2.7, docs/model.md §2.5]: observed
//! aggregations over the collisions the fitted kernel predicts while
//! aggregation was on. For random coalescence it estimates p (less refusals).
//!
//! Given the collisions, aggregations are binomial; the interval is the
//! Clopper–Pearson interval of A out of the observed active collisions,
//! scaled by observed/predicted collisions (≈ 1 when η fits).

use schemas::messages::Interval;

use crate::estimators::eta_fit::{EtaFit, shear_kernel_m3};
use crate::estimators::tally::Tally;
use crate::stats::intervals::binomial_proportion;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Efficiency {
    pub k0: f64,
    pub ci95: Interval,
    pub aggregations: u64,
    /// Collisions the fitted kernel predicts while aggregation was on.
    pub predicted_collisions: f64,
}

pub fn fit_efficiency(t: &Tally, eta: &EtaFit, v0_m3: f64) -> Efficiency {
    fit_efficiency_with(t, |i, j| eta.ml_per_s * shear_kernel_m3(i, j, v0_m3))
}

/// [`fit_efficiency`] against the collisions `kernel` (m³/s a pair)
/// predicts: the efficiency of another collision kernel than the shear
/// kernel ([`crate::estimators::collision_models`]).
pub fn fit_efficiency_with(t: &Tally, kernel: impl Fn(u32, u32) -> f64) -> Efficiency {
    let predicted: f64 = t
        .pairs
        .iter()
        .map(|(&(i, j), p)| kernel(i, j) * p.active_exposure_per_volume)
        .sum();
    let a = t.aggregations;
    if predicted <= 0.0 || t.active_collisions == 0 {
        return Efficiency {
            k0: 0.0,
            ci95: Interval { lo: 0.0, hi: 1.0 },
            aggregations: a,
            predicted_collisions: predicted,
        };
    }
    let scale = t.active_collisions as f64 / predicted;
    let cp = binomial_proportion(a, t.active_collisions, 0.05);
    Efficiency {
        k0: a as f64 / predicted,
        ci95: Interval {
            lo: cp.lo * scale,
            hi: cp.hi * scale,
        },
        aggregations: a,
        predicted_collisions: predicted,
    }
}
