//! Exact confidence intervals for counts.

use statrs::distribution::{Beta, ChiSquared, ContinuousCDF};

use schemas::messages::Interval;

/// Exact (Garwood) interval for the mean of a Poisson count `n` at
/// confidence 1 − alpha: [χ²(α/2; 2n)/2, χ²(1 − α/2; 2n + 2)/2].
pub fn poisson_mean(n: u64, alpha: f64) -> Interval {
    let lo = if n == 0 {
        0.0
    } else {
        ChiSquared::new(2.0 * n as f64).map_or(0.0, |d| d.inverse_cdf(alpha / 2.0) / 2.0)
    };
    let hi = ChiSquared::new(2.0 * n as f64 + 2.0)
        .map_or(f64::INFINITY, |d| d.inverse_cdf(1.0 - alpha / 2.0) / 2.0);
    Interval { lo, hi }
}

/// Clopper–Pearson interval for a binomial proportion, `k` successes of `n`.
pub fn binomial_proportion(k: u64, n: u64, alpha: f64) -> Interval {
    if n == 0 {
        return Interval { lo: 0.0, hi: 1.0 };
    }
    let (k, n) = (k as f64, n as f64);
    let lo = if k == 0.0 {
        0.0
    } else {
        Beta::new(k, n - k + 1.0).map_or(0.0, |d| d.inverse_cdf(alpha / 2.0))
    };
    let hi = if k == n {
        1.0
    } else {
        Beta::new(k + 1.0, n - k).map_or(1.0, |d| d.inverse_cdf(1.0 - alpha / 2.0))
    };
    Interval { lo, hi }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poisson_bounds_match_published_values() {
        // Garwood 95 % bounds for n = 0, 1, 10 (standard tables).
        let i0 = poisson_mean(0, 0.05);
        assert!(i0.lo == 0.0 && (i0.hi - 3.689).abs() < 1e-3, "{i0:?}");
        let i1 = poisson_mean(1, 0.05);
        assert!(
            (i1.lo - 0.0253).abs() < 1e-4 && (i1.hi - 5.572).abs() < 1e-3,
            "{i1:?}"
        );
        let i10 = poisson_mean(10, 0.05);
        assert!(
            (i10.lo - 4.795).abs() < 1e-3 && (i10.hi - 18.39).abs() < 1e-2,
            "{i10:?}"
        );
    }

    #[test]
    fn clopper_pearson_matches_published_values() {
        // 95 % for 5 of 20: [0.0866, 0.4910].
        let i = binomial_proportion(5, 20, 0.05);
        assert!(
            (i.lo - 0.0866).abs() < 1e-4 && (i.hi - 0.4910).abs() < 1e-4,
            "{i:?}"
        );
    }
}
