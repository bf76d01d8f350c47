//! The bed parameter η of the shear kernel K(x, y) = η (x^⅓ + y^⅓)³
//! [T2.11, T4.4], from collision counts between size classes.
//!
//! Two estimators over the pairs (i, j) with K_ij = V0 (i^⅓ + j^⅓)³:
//! * the study's least squares [T5.6]: with the measured collision frequency
//!   K'_ij = N_ij / Σ_w (E_ij,w / V_bed,w) [docs/model.md §2.4],
//!   η = Σ K'_ij K_ij / Σ K_ij², relative error ‖K' − ηK‖₂ / ‖K'‖₂ [T5.7].
//!   The sum runs over the pairs the study fits: those with enough exposure
//!   to measure K' at all, here an expected count (under the ML η) of at
//!   least [`LS_MIN_EXPECTED`]. Selecting on exposure, not on the count,
//!   keeps the fit unbiased; without it the rare classes that aggregation
//!   creates (one particle, tiny exposure, large K_ij) dominate the
//!   unweighted sum and its scatter grows by two orders of magnitude;
//! * Poisson maximum likelihood: counts N_ij ~ Poisson(η K_ij X_ij) with
//!   X_ij = Σ_w E_ij,w / V_bed,w, so η̂ = Σ N_ij / Σ K_ij X_ij, and since
//!   Σ N_ij is Poisson too, the exact (Garwood) bounds of its mean divided by
//!   Σ K_ij X_ij are a 95 % interval for η.

use schemas::messages::Interval;

use crate::estimators::tally::Tally;
use crate::stats::intervals::poisson_mean;

/// Both estimates of η, 1/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EtaFit {
    pub ml_per_s: f64,
    pub ml_ci95: Interval,
    pub ls_per_s: f64,
    pub ls_rel_err: f64,
    pub collisions: u64,
    /// Σ K_ij X_ij: collisions expected per unit η (s).
    pub expected_per_eta: f64,
}

/// (i^⅓ + j^⅓)³ V0, m³.
pub fn shear_kernel_m3(i: u32, j: u32, v0_m3: f64) -> f64 {
    let s = (i as f64).cbrt() + (j as f64).cbrt();
    v0_m3 * s * s * s
}

/// Pairs enter the least-squares fit when the ML kernel expects at least
/// this many collisions from their exposure.
pub const LS_MIN_EXPECTED: f64 = 10.0;

/// Fits η to everything tallied so far.
pub fn fit_eta(t: &Tally, v0_m3: f64) -> EtaFit {
    let expected: f64 = t
        .pairs
        .iter()
        .map(|(&(i, j), p)| shear_kernel_m3(i, j, v0_m3) * p.exposure_per_volume)
        .sum();
    let n = t.collisions;
    let ml = if expected > 0.0 {
        n as f64 / expected
    } else {
        0.0
    };
    let (mut kk, mut kpk, mut kpkp) = (0.0, 0.0, 0.0);
    let mut fitted_pairs = Vec::new();
    for (&(i, j), p) in &t.pairs {
        let k = shear_kernel_m3(i, j, v0_m3);
        if p.exposure_per_volume > 0.0 && ml * k * p.exposure_per_volume >= LS_MIN_EXPECTED {
            let measured = p.collisions as f64 / p.exposure_per_volume;
            kk += k * k;
            kpk += measured * k;
            kpkp += measured * measured;
            fitted_pairs.push((k, measured));
        }
    }
    let n = t.collisions;
    let ml = if expected > 0.0 {
        n as f64 / expected
    } else {
        0.0
    };
    let ci = poisson_mean(n, 0.05);
    let ml_ci95 = if expected > 0.0 {
        Interval {
            lo: ci.lo / expected,
            hi: ci.hi / expected,
        }
    } else {
        Interval {
            lo: 0.0,
            hi: f64::MAX,
        }
    };
    let ls = if kk > 0.0 { kpk / kk } else { 0.0 };
    let resid: f64 = fitted_pairs.iter().map(|(k, m)| (m - ls * k).powi(2)).sum();
    let ls_rel_err = if kpkp > 0.0 {
        (resid / kpkp).sqrt()
    } else {
        0.0
    };
    EtaFit {
        ml_per_s: ml,
        ml_ci95,
        ls_per_s: ls,
        ls_rel_err,
        collisions: n,
        expected_per_eta: expected,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimators::tally::PairTally;

    /// Counts exactly at their expectation give back η exactly, and a zero
    /// least-squares residual.
    #[test]
    fn noiseless_counts_recover_eta_exactly() {
        let (eta, v0) = (12.5, 5e-10);
        let mut t = Tally::default();
        for (i, j, x) in [(1u32, 1u32, 4e12), (1, 2, 8e12), (2, 2, 2e12), (1, 3, 1e12)] {
            let n = eta * shear_kernel_m3(i, j, v0) * x;
            let n = n.round();
            // choose the exposure that makes n exact
            let x = n / (eta * shear_kernel_m3(i, j, v0));
            t.pairs.insert(
                (i, j),
                PairTally {
                    collisions: n as u64,
                    exposure_per_volume: x,
                    ..Default::default()
                },
            );
            t.collisions += n as u64;
        }
        let f = fit_eta(&t, v0);
        assert!((f.ml_per_s - eta).abs() < 1e-12 * eta, "{f:?}");
        assert!((f.ls_per_s - eta).abs() < 1e-12 * eta, "{f:?}");
        assert!(f.ls_rel_err < 1e-12);
        assert!(f.ml_ci95.contains(eta));
    }
}
