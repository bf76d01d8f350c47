//! Choosing among fitted models and one-parameter profile likelihoods:
//! the corrected Akaike criterion, the maximum of a profile and its 95 %
//! interval.

use schemas::messages::Interval;

/// AICc = −2 ℓ + 2k + 2k(k + 1)/(n − k − 1) for k parameters fitted to n
/// points; infinite where n ≤ k + 1 (too few points for the model).
pub fn aicc(minus_two_log_likelihood: f64, k: usize, n: usize) -> f64 {
    if n <= k + 1 {
        return f64::INFINITY;
    }
    let (k, n) = (k as f64, n as f64);
    minus_two_log_likelihood + 2.0 * k + 2.0 * k * (k + 1.0) / (n - k - 1.0)
}

/// χ²₁'s 95 % quantile: a profile-likelihood interval holds the parameter
/// values whose ℓ lies within half of it of the top.
const CHI2_1_95: f64 = 3.841_458_820_694_124;

/// The maximum of a unimodal profile likelihood `f` on [lo, hi] by golden
/// sections, to `tol` in its parameter, and its 95 % interval; returns the
/// parameter, ℓ there and the interval (an end of the range where ℓ stays
/// within the level on that side).
pub fn profile_maximum(f: impl Fn(f64) -> f64, lo: f64, hi: f64, tol: f64) -> (f64, f64, Interval) {
    let best = golden_max(&f, lo, hi, tol);
    let top = f(best);
    let level = top - CHI2_1_95 / 2.0;
    (
        best,
        top,
        Interval {
            lo: crossing(&f, level, lo, best),
            hi: crossing(&f, level, best, hi),
        },
    )
}

/// The maximum of a unimodal `f` on [lo, hi] by golden sections.
fn golden_max(f: impl Fn(f64) -> f64, mut lo: f64, mut hi: f64, tol: f64) -> f64 {
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let (mut x1, mut x2) = (hi - g * (hi - lo), lo + g * (hi - lo));
    let (mut f1, mut f2) = (f(x1), f(x2));
    while hi - lo > tol {
        if f1 < f2 {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + g * (hi - lo);
            f2 = f(x2);
        } else {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - g * (hi - lo);
            f1 = f(x1);
        }
    }
    (lo + hi) / 2.0
}

/// Where the monotone `f` crosses `level` in [lo, hi], by bisection; the
/// end nearer the level where it does not cross.
fn crossing(f: impl Fn(f64) -> f64, level: f64, mut lo: f64, mut hi: f64) -> f64 {
    let (f_lo, f_hi) = (f(lo), f(hi));
    if (f_lo - level).signum() == (f_hi - level).signum() {
        return if (f_lo - level).abs() < (f_hi - level).abs() {
            lo
        } else {
            hi
        };
    }
    let rising = f_hi > f_lo;
    for _ in 0..100 {
        let mid = (lo + hi) / 2.0;
        if (f(mid) > level) == rising {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    (lo + hi) / 2.0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A quadratic profile ℓ(x) = −(x − 2)²/(2 · 0.5²) is a normal
    /// likelihood: its top at 2 and its 95 % interval 2 ± 1.96 · 0.5.
    #[test]
    fn a_normal_profile_gives_its_mean_and_interval() {
        let (x, top, ci) = profile_maximum(|x| -(x - 2.0).powi(2) / 0.5, -10.0, 10.0, 1e-9);
        assert!((x - 2.0).abs() < 1e-6 && top.abs() < 1e-9, "{x} {top}");
        let half = CHI2_1_95.sqrt() * 0.5;
        assert!((ci.lo - (2.0 - half)).abs() < 1e-6 && (ci.hi - (2.0 + half)).abs() < 1e-6);
    }

    #[test]
    fn aicc_penalises_parameters_and_refuses_too_few_points() {
        assert_eq!(aicc(10.0, 1, 10), 10.0 + 2.0 + 4.0 / 8.0);
        assert!(aicc(10.0, 3, 4).is_infinite());
    }
}
