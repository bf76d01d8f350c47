//! The aggregation efficiency by merged size: merges per collision as a
//! power of the merged particle's volume, E(v) = E1 (v/V0)^−α.
//!
//! The study's kernel factorises, K = K0(t) · η (x^⅓ + y^⅓)³, with one
//! efficiency for every pair. A bed whose merges need room (a merged
//! sphere must overlap nothing) refuses the large ones far more often, so
//! its efficiency falls with the merged volume v = x + y; this fit says by
//! how much. The merges of the pairs of one merged volume are Poisson with
//! mean E(v) c_v (c_v their collisions while aggregation was on: counted,
//! for `coupler report`, or as the fitted kernel predicts them, for the
//! feed, as K0 is defined); for a
//! given α the maximum-likelihood E1 is M / Σ c_v (v/V0)^−α (M all
//! merges), which leaves a one-dimensional profile likelihood in α,
//! Σ m_v ln(c_v v^−α) − M ln Σ c_v v^−α + const: a linear term less a
//! log-sum-exp, so concave, and maximised by golden-section search; α's
//! 95 % interval is where
//! the profile lies within χ²₁(0.95)/2 = 1.92 of its maximum.

use schemas::messages::{Interval, StatsWindow};

/// E(v) = e1 · (v/V0)^−alpha.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SizeLaw {
    pub e1: f64,
    pub alpha: f64,
    pub alpha_ci95: Interval,
    /// Merges behind the fit.
    pub merges: u64,
}

impl SizeLaw {
    /// Merges per collision at merged volume `v_in_v0` (in V0).
    pub fn at(&self, v_in_v0: f64) -> f64 {
        self.e1 * v_in_v0.powf(-self.alpha)
    }
}

/// Collisions and merges of one merged volume (in V0) while aggregation was on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MergedVolume {
    pub v_in_v0: f64,
    /// The collisions the merges are counted against.
    pub collisions: f64,
    pub merges: u64,
}

/// The windows' pairs summed by merged volume i + j (classes are volumes
/// in V0), over the windows that start at or after `aggregation_from_s`;
/// in increasing volume.
pub fn by_merged_volume(stats: &[StatsWindow], aggregation_from_s: f64) -> Vec<MergedVolume> {
    let mut sums = std::collections::BTreeMap::<u32, (u64, u64)>::new();
    for w in stats.iter().filter(|w| w.t0_s >= aggregation_from_s) {
        for p in &w.pairs {
            let s = sums.entry(p.i + p.j).or_default();
            s.0 += p.collisions;
            s.1 += p.aggregations;
        }
    }
    sums.into_iter()
        .map(|(v, (collisions, merges))| MergedVolume {
            v_in_v0: v as f64,
            collisions: collisions as f64,
            merges,
        })
        .collect()
}

/// χ²₁(0.95) / 2: the profile likelihood's drop at the 95 % bounds.
const HALF_CHI2_95: f64 = 1.920_729_4;
/// The search range of α: a fall steeper than v^−8 or a rise faster than
/// v^4 is not an efficiency this fit is meant for.
const ALPHA_RANGE: (f64, f64) = (-4.0, 8.0);

/// The fit, or `None` without merges at two merged volumes at least (α is
/// then not determined).
pub fn fit_size_law(data: &[MergedVolume]) -> Option<SizeLaw> {
    let used: Vec<&MergedVolume> = data.iter().filter(|d| d.collisions > 0.0).collect();
    let merges: u64 = used.iter().map(|d| d.merges).sum();
    if used.iter().filter(|d| d.merges > 0).count() < 2 {
        return None;
    }
    let e1_of = |alpha: f64| {
        merges as f64
            / used
                .iter()
                .map(|d| d.collisions * d.v_in_v0.powf(-alpha))
                .sum::<f64>()
    };
    // the profile log-likelihood, up to a constant: Σ m ln μ − Σ μ with
    // Σ μ = M at the profile's E1
    let profile = |alpha: f64| {
        let e1 = e1_of(alpha);
        used.iter()
            .filter(|d| d.merges > 0)
            .map(|d| d.merges as f64 * (e1 * d.collisions * d.v_in_v0.powf(-alpha)).ln())
            .sum::<f64>()
            - merges as f64
    };
    let alpha = golden_max(&profile, ALPHA_RANGE.0, ALPHA_RANGE.1);
    let top = profile(alpha);
    let bound = |outer: f64| {
        // profile(alpha) − top + 1.92 changes sign between alpha and outer
        // (or the range ends first)
        let f = |a: f64| profile(a) - top + HALF_CHI2_95;
        if f(outer) > 0.0 {
            return outer;
        }
        let (mut inside, mut out) = (alpha, outer);
        for _ in 0..100 {
            let mid = 0.5 * (inside + out);
            if f(mid) > 0.0 {
                inside = mid
            } else {
                out = mid
            }
        }
        0.5 * (inside + out)
    };
    Some(SizeLaw {
        e1: e1_of(alpha),
        alpha,
        alpha_ci95: Interval {
            lo: bound(ALPHA_RANGE.0),
            hi: bound(ALPHA_RANGE.1),
        },
        merges,
    })
}

/// The maximum of a unimodal `f` on [lo, hi], to 1e-9 of the range.
fn golden_max(f: &impl Fn(f64) -> f64, mut lo: f64, mut hi: f64) -> f64 {
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let (mut a, mut b) = (hi - g * (hi - lo), lo + g * (hi - lo));
    let (mut fa, mut fb) = (f(a), f(b));
    while hi - lo > 1e-9 * (ALPHA_RANGE.1 - ALPHA_RANGE.0) {
        if fa < fb {
            lo = a;
            (a, fa) = (b, fb);
            b = lo + g * (hi - lo);
            fb = f(b);
        } else {
            hi = b;
            (b, fb) = (a, fa);
            a = hi - g * (hi - lo);
            fa = f(a);
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn exact(e1: f64, alpha: f64, scale: f64) -> Vec<MergedVolume> {
        (2..=30)
            .map(|v| {
                let collisions = (scale * 1e6 * (v as f64).sqrt()).round();
                let mean = e1 * (v as f64).powf(-alpha) * collisions;
                MergedVolume {
                    v_in_v0: v as f64,
                    collisions,
                    merges: mean.round() as u64,
                }
            })
            .collect()
    }

    #[test]
    fn merges_at_their_mean_give_back_the_law() {
        // merges rounded from their means: the fit recovers α to the
        // rounding (~1e-3 relative at ~1e3–1e5 merges a volume)
        for (e1, alpha) in [(3.5e-4, 1.63), (2e-5, 0.0), (1e-4, -0.5)] {
            let law = fit_size_law(&exact(e1, alpha, 100.0)).unwrap();
            assert!((law.alpha - alpha).abs() < 2e-3, "{alpha}: {law:?}");
            assert!((law.e1 / e1 - 1.0).abs() < 1e-2, "{e1}: {law:?}");
            assert!(law.alpha_ci95.contains(law.alpha));
            assert!(law.alpha_ci95.hi - law.alpha_ci95.lo < 0.05, "{law:?}");
        }
    }

    #[test]
    fn the_interval_narrows_as_the_square_root_of_the_merges() {
        let few = fit_size_law(&exact(3.5e-4, 1.63, 1.0)).unwrap();
        let many = fit_size_law(&exact(3.5e-4, 1.63, 100.0)).unwrap();
        let width = |l: &SizeLaw| l.alpha_ci95.hi - l.alpha_ci95.lo;
        let ratio = width(&few) / width(&many);
        // 100 × the merges: a tenth of the width (the rounding of the few
        // merges moves it by some per cent)
        assert!((ratio / 10.0 - 1.0).abs() < 0.1, "{ratio}");
        assert!(few.alpha_ci95.contains(1.63), "{few:?}");
    }

    #[test]
    fn one_merged_volume_or_none_determines_no_law() {
        let mut one = exact(3.5e-4, 1.63, 100.0);
        for d in one.iter_mut().skip(1) {
            d.merges = 0;
        }
        assert_eq!(fit_size_law(&one), None);
        assert_eq!(fit_size_law(&[]), None);
    }
}
