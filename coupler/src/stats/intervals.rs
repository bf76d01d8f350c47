//! Exact confidence intervals for counts, in bounded time at any count
//! (the incomplete gamma and beta functions are in [`crate::stats::incomplete`]).

use schemas::messages::Interval;

use crate::stats::incomplete::{Tail, beta_quantile, binomial_quantile, gamma_quantile};

/// Exact (Garwood) interval for the mean of a Poisson count `n` at
/// confidence 1 − alpha: [χ²(α/2; 2n)/2, χ²(1 − α/2; 2n + 2)/2], i.e. the
/// λ with P(n, λ) = α/2 and Q(n + 1, λ) = α/2.
pub fn poisson_mean(n: u64, alpha: f64) -> Interval {
    let lo = if n == 0 {
        0.0
    } else {
        gamma_quantile(n as f64, alpha / 2.0, Tail::Lower)
    };
    let hi = gamma_quantile(n as f64 + 1.0, alpha / 2.0, Tail::Upper);
    Interval { lo, hi }
}

/// Clopper–Pearson interval for a binomial proportion, `k` successes of
/// `n`: the p with P(X ≥ k) = α/2 and P(X ≤ k) = α/2, X ~ Binomial(n, p).
pub fn binomial_proportion(k: u64, n: u64, alpha: f64) -> Interval {
    if n == 0 {
        return Interval { lo: 0.0, hi: 1.0 };
    }
    let k = k.min(n);
    let (kf, nf) = (k as f64, n as f64);
    let lo = if k == 0 {
        0.0
    } else {
        binomial_quantile(kf, nf, alpha / 2.0, Tail::Lower).0
    };
    let hi = if k == n {
        1.0
    } else {
        // P(X ≤ k) = P(X < k + 1)
        binomial_quantile(kf + 1.0, nf, alpha / 2.0, Tail::Upper).0
    };
    Interval { lo, hi }
}

/// The two-sided Student t quantile t(1 − α/2; ν): P(|T| > t) = α is
/// I_x(ν/2, ½) = α at x = ν/(ν + t²).
pub fn student_t_two_sided(nu: f64, alpha: f64) -> f64 {
    let (x, y) = beta_quantile(0.5 * nu, 0.5, alpha, Tail::Lower);
    (nu * y / x).sqrt()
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
