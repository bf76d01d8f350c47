//! Which efficiency the bed's merges follow: candidate efficiencies per
//! class pair fitted by binomial maximum likelihood to the merges among
//! the collisions while aggregation was on, compared by AICc (the kernel
//! is the collision kernel times the efficiency; docs/model.md §2.7).
//!
//! Of C_ij collisions of pair (i, j) with aggregation on, M_ij merged:
//! M_ij ~ Binomial(C_ij, e_ij). The models:
//!
//! * [`EfficiencyModel::Constant`], the study's K0: one e for every pair;
//! * [`EfficiencyModel::MergedSize`]: e_ij = e1 (i + j)^−α, falling with the
//!   merged volume (the room a merged particle needs);
//! * [`EfficiencyModel::Pooled`]: each pair's own e_ij, pooled toward the
//!   merged-size law where its counts are few: e_ij ~ Beta(κ μ_ij,
//!   κ (1 − μ_ij)) about the law's μ_ij = e1 (i + j)^−α, so that M_ij is
//!   beta-binomial; κ (in collisions) by maximum marginal likelihood, and
//!   each pair's efficiency its posterior mean (M_ij + κ μ_ij)/(C_ij + κ):
//!   its own M_ij/C_ij where C_ij ≫ κ, the law where C_ij ≪ κ, and the law
//!   for a pair the bed has not made. κ → ∞ is the merged-size law, so
//!   AICc weighs the one parameter more against the spread it explains;
//! * [`EfficiencyModel::PerPair`]: one e_ij a pair, the saturated model
//!   (its deviance is 0; the others' is their lack of fit).

use schemas::messages::Interval;

use crate::estimators::tally::Tally;
use crate::stats::incomplete::ln_gamma;
use crate::stats::intervals::{binomial_proportion, poisson_mean};
use crate::stats::likelihood::{aicc, profile_maximum};

/// A candidate efficiency.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EfficiencyModel {
    Constant,
    MergedSize,
    Pooled,
    PerPair,
}

impl EfficiencyModel {
    pub const ALL: [EfficiencyModel; 4] = [
        EfficiencyModel::Constant,
        EfficiencyModel::MergedSize,
        EfficiencyModel::Pooled,
        EfficiencyModel::PerPair,
    ];

    pub fn name(self) -> &'static str {
        match self {
            EfficiencyModel::Constant => "constant",
            EfficiencyModel::MergedSize => "merged-size",
            EfficiencyModel::Pooled => "pooled per-pair",
            EfficiencyModel::PerPair => "per-pair",
        }
    }
}

/// One model fitted to the merges.
#[derive(Debug, Clone, PartialEq)]
pub struct EfficiencyFit {
    pub model: EfficiencyModel,
    /// e (constant) or e1 (merged size), with its 95 % interval; NaN for
    /// the per-pair model.
    pub e: f64,
    pub e_ci95: Interval,
    /// α of the merged-size model (and of the law the pooled model pools
    /// toward) and its profile-likelihood 95 % interval.
    pub alpha: Option<(f64, Interval)>,
    /// The pooled model's κ, collisions, and its profile 95 % interval in
    /// κ (an end of the search range where the likelihood stays high).
    pub kappa: Option<(f64, Interval)>,
    pub log_likelihood: f64,
    /// Infinite where the pairs are too few (always for the per-pair model).
    pub aicc: f64,
    /// 2 (ℓ_per-pair − ℓ).
    pub deviance: f64,
    /// Pairs with collisions while aggregation was on.
    pub pairs: usize,
}

/// (i, j, collisions with aggregation on, merges).
fn data(t: &Tally) -> Vec<(u32, u32, f64, f64)> {
    t.pairs
        .iter()
        .filter(|(_, p)| p.active_collisions > 0)
        .map(|(&(i, j), p)| (i, j, p.active_collisions as f64, p.aggregations as f64))
        .collect()
}

/// Σ [ln C(c, m) + m ln e + (c − m) ln(1 − e)].
fn log_likelihood(points: impl Iterator<Item = (f64, f64, f64)>) -> f64 {
    points
        .map(|(c, m, e)| {
            let choose = ln_gamma(c + 1.0) - ln_gamma(m + 1.0) - ln_gamma(c - m + 1.0);
            let hits = if m > 0.0 { m * e.ln() } else { 0.0 };
            let misses = if c > m { (c - m) * (-e).ln_1p() } else { 0.0 };
            choose + hits + misses
        })
        .sum()
}

/// For fixed α, the ML e1 of e1 (i + j)^−α and ℓ. Merges are rare (e ≪ 1),
/// so e1 = ΣM / Σ C (i + j)^−α, the Poisson limit of the binomial ML,
/// clamped below 1 for each pair.
fn merged_size_at(d: &[(u32, u32, f64, f64)], alpha: f64) -> (f64, f64) {
    let merges: f64 = d.iter().map(|p| p.3).sum();
    let weight: f64 = d
        .iter()
        .map(|&(i, j, c, _)| c * ((i + j) as f64).powf(-alpha))
        .sum();
    let e1 = merges / weight;
    let ll = log_likelihood(d.iter().map(|&(i, j, c, m)| {
        let e = (e1 * ((i + j) as f64).powf(-alpha)).min(1.0 - 1e-12);
        (c, m, e)
    }));
    (e1, ll)
}

/// The range α is searched in.
pub const ALPHA_RANGE: (f64, f64) = (-4.0, 8.0);

/// The range ln κ is searched in: from one collision's weight to far
/// beyond any pair's collisions (where the pooled model is the law).
pub const LN_KAPPA_RANGE: (f64, f64) = (0.0, 46.0);

/// ln Γ(x + n) − ln Γ(x), the log of the rising factorial, for x > 0 and
/// n ≥ 0: by the Stirling series' difference where x is large (there the
/// two ln Γ would cancel to a few digits), else as written.
fn ln_rising(x: f64, n: f64) -> f64 {
    if n == 0.0 {
        return 0.0;
    }
    if x < 1e4 {
        return ln_gamma(x + n) - ln_gamma(x);
    }
    let y = x + n;
    (x - 0.5) * (n / x).ln_1p() + n * y.ln() - n + (1.0 / y - 1.0 / x) / 12.0
        - (1.0 / (y * y * y) - 1.0 / (x * x * x)) / 360.0
}

/// The beta-binomial ℓ of the merges about the law `mu` with strength κ.
fn pooled_log_likelihood(
    d: &[(u32, u32, f64, f64)],
    mu: impl Fn(u32, u32) -> f64,
    kappa: f64,
) -> f64 {
    d.iter()
        .map(|&(i, j, c, m)| {
            let mu = mu(i, j);
            let (a, b) = (kappa * mu, kappa * (1.0 - mu));
            let choose = ln_gamma(c + 1.0) - ln_gamma(m + 1.0) - ln_gamma(c - m + 1.0);
            choose + ln_rising(a, m) + ln_rising(b, c - m) - ln_rising(kappa, c)
        })
        .sum()
}

/// The pooling strength κ about the law (e1, α) by maximum marginal
/// likelihood, with ℓ there and κ's profile 95 % interval.
pub fn fit_kappa(t: &Tally, e1: f64, alpha: f64) -> (f64, f64, Interval) {
    let d = data(t);
    let mu = law_at(e1, alpha);
    let (lo, hi) = LN_KAPPA_RANGE;
    let (ln_k, ll, ci) =
        profile_maximum(|lk| pooled_log_likelihood(&d, &mu, lk.exp()), lo, hi, 1e-6);
    (
        ln_k.exp(),
        ll,
        Interval {
            lo: ci.lo.exp(),
            hi: ci.hi.exp(),
        },
    )
}

/// The merged-size law e1 (i + j)^−α at a pair, below 1.
fn law_at(e1: f64, alpha: f64) -> impl Fn(u32, u32) -> f64 {
    move |i, j| (e1 * ((i + j) as f64).powf(-alpha)).min(1.0 - 1e-12)
}

/// One pair's efficiency under the pooled model, beside the law's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairEfficiency {
    pub i: u32,
    pub j: u32,
    /// (M_ij + κ μ_ij)/(C_ij + κ).
    pub pooled: f64,
    /// μ_ij = e1 (i + j)^−α.
    pub law: f64,
}

/// Every pair's pooled efficiency about the law (e1, α) with strength κ:
/// the pairs with collisions while aggregation was on, in pair order.
pub fn pair_efficiencies(t: &Tally, e1: f64, alpha: f64, kappa: f64) -> Vec<PairEfficiency> {
    let mu = law_at(e1, alpha);
    data(t)
        .into_iter()
        .map(|(i, j, c, m)| PairEfficiency {
            i,
            j,
            pooled: (m + kappa * mu(i, j)) / (c + kappa),
            law: mu(i, j),
        })
        .collect()
}

/// `model` fitted to the merges tallied; None without a merge.
pub fn fit(model: EfficiencyModel, t: &Tally) -> Option<EfficiencyFit> {
    let d = data(t);
    let (collisions, merges): (f64, f64) = d.iter().fold((0.0, 0.0), |a, p| (a.0 + p.2, a.1 + p.3));
    if merges == 0.0 {
        return None;
    }
    if model == EfficiencyModel::Pooled {
        return fit(EfficiencyModel::MergedSize, t).and_then(|law| pooled_about(&law, t));
    }
    let n = d.len();
    let saturated = saturated_log_likelihood(&d);
    let nan = Interval {
        lo: f64::NAN,
        hi: f64::NAN,
    };
    let (e, e_ci95, alpha, ll, k) = match model {
        EfficiencyModel::Constant => {
            let e = merges / collisions;
            let ci = binomial_proportion(merges as u64, collisions as u64, 0.05);
            let ll = log_likelihood(d.iter().map(|&(_, _, c, m)| (c, m, e)));
            (e, ci, None, ll, 1)
        }
        EfficiencyModel::MergedSize => {
            let (lo, hi) = ALPHA_RANGE;
            let (alpha, _, ci) = profile_maximum(|a| merged_size_at(&d, a).1, lo, hi, 1e-7);
            let (e1, ll) = merged_size_at(&d, alpha);
            // e1's interval at the fitted α: Garwood on the merges over the
            // weighted collisions (the Poisson limit)
            let weight: f64 = d
                .iter()
                .map(|&(i, j, c, _)| c * ((i + j) as f64).powf(-alpha))
                .sum();
            let p = poisson_mean(merges as u64, 0.05);
            (
                e1,
                Interval {
                    lo: p.lo / weight,
                    hi: p.hi / weight,
                },
                Some((alpha, ci)),
                ll,
                2,
            )
        }
        EfficiencyModel::PerPair => (f64::NAN, nan, None, saturated, n),
        EfficiencyModel::Pooled => unreachable!("fitted about the merged-size law above"),
    };
    Some(EfficiencyFit {
        model,
        e,
        e_ci95,
        alpha,
        kappa: None,
        log_likelihood: ll,
        aicc: aicc(-2.0 * ll, k, n),
        deviance: 2.0 * (saturated - ll),
        pairs: n,
    })
}

/// ℓ of one efficiency a pair, each its own merges per collision.
fn saturated_log_likelihood(d: &[(u32, u32, f64, f64)]) -> f64 {
    log_likelihood(
        d.iter()
            .map(|&(_, _, c, m)| (c, m, (m / c).clamp(1e-300, 1.0))),
    )
}

/// The pooled model about the merged-size fit `law`'s ML (e1, α): κ's
/// profile at them (the joint maximum is at least as high, so its AICc
/// is at most this one).
fn pooled_about(law: &EfficiencyFit, t: &Tally) -> Option<EfficiencyFit> {
    let (a, _) = law.alpha?;
    let (k, ll, ci) = fit_kappa(t, law.e, a);
    Some(EfficiencyFit {
        model: EfficiencyModel::Pooled,
        kappa: Some((k, ci)),
        log_likelihood: ll,
        aicc: aicc(-2.0 * ll, 3, law.pairs),
        deviance: 2.0 * (saturated_log_likelihood(&data(t)) - ll),
        ..law.clone()
    })
}

/// Every model fitted, the lowest AICc first (the pooled model about the
/// merged-size fit made here).
pub fn compare(t: &Tally) -> Vec<EfficiencyFit> {
    let mut fits: Vec<EfficiencyFit> = EfficiencyModel::ALL
        .iter()
        .filter(|&&m| m != EfficiencyModel::Pooled)
        .filter_map(|&m| fit(m, t))
        .collect();
    // in `ALL`'s order (after the law), so that ties sort as before
    if let Some(at) = fits
        .iter()
        .position(|f| f.model == EfficiencyModel::MergedSize)
        && let Some(pooled) = pooled_about(&fits[at], t)
    {
        fits.insert(at + 1, pooled);
    }
    fits.sort_by(|a, b| a.aicc.total_cmp(&b.aicc));
    fits
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Binomial, Distribution};

    /// 10 classes, 2·10⁵/(i j) collisions a pair with aggregation on, and
    /// merges drawn from `truth`'s efficiency.
    fn synthetic(truth: impl Fn(u32, u32) -> f64, seed: u64) -> Tally {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let mut t = Tally::default();
        for i in 1..=10u32 {
            for j in i..=10 {
                let c = (2e5 / (i * j) as f64) as u64;
                let m = Binomial::new(c, truth(i, j)).unwrap().sample(&mut rng);
                let p = t.pairs.entry((i, j)).or_default();
                p.collisions = c;
                p.active_collisions = c;
                p.aggregations = m;
                t.active_collisions += c;
                t.aggregations += m;
            }
        }
        t
    }

    fn constant(_: u32, _: u32) -> f64 {
        2e-3
    }

    fn sized(i: u32, j: u32) -> f64 {
        0.02 * ((i + j) as f64).powf(-1.6)
    }

    /// AICc picks the efficiency the merges came from, and the fitted
    /// parameters' intervals hold the truth in (nearly) every seed.
    #[test]
    fn aicc_picks_the_efficiency_the_merges_came_from() {
        let (mut e_in, mut alpha_in) = (0, 0);
        for seed in 0..40 {
            let t = synthetic(sized, seed);
            // the pooled model, nested about the law, may edge it by
            // chance (how often: the pooled model's test)
            let fits: Vec<EfficiencyFit> = compare(&t)
                .into_iter()
                .filter(|f| f.model != EfficiencyModel::Pooled)
                .collect();
            assert_eq!(fits[0].model, EfficiencyModel::MergedSize, "seed {seed}");
            let (alpha, ci) = fits[0].alpha.unwrap();
            assert!((alpha - 1.6).abs() < 0.2, "seed {seed}: α = {alpha}");
            alpha_in += usize::from(ci.lo <= 1.6 && 1.6 <= ci.hi);
            let t = synthetic(constant, seed);
            let c = fit(EfficiencyModel::Constant, &t).unwrap();
            e_in += usize::from(c.e_ci95.lo <= 2e-3 && 2e-3 <= c.e_ci95.hi);
            // the constant is nested in the merged-size law at α = 0
            let m = fit(EfficiencyModel::MergedSize, &t).unwrap();
            assert!(m.log_likelihood >= c.log_likelihood - 1e-6, "seed {seed}");
            assert!(m.alpha.unwrap().0.abs() < 0.3, "seed {seed}: {:?}", m.alpha);
        }
        // 95 % intervals over 40 seeds: at least 34 (binomial, p < 1 %)
        assert!(alpha_in >= 34 && e_in >= 34, "α {alpha_in}, e {e_in} of 40");
    }

    /// The per-pair model is the ceiling: deviances ≥ 0, and a right
    /// model's is about its degrees of freedom.
    #[test]
    fn the_per_pair_model_is_the_ceiling() {
        let fits = compare(&synthetic(sized, 3));
        for f in &fits {
            assert!(f.deviance >= -1e-6, "{f:?}");
        }
        let of = |m| fits.iter().find(|f| f.model == m).unwrap();
        let n = of(EfficiencyModel::MergedSize).pairs as f64;
        let d = of(EfficiencyModel::MergedSize).deviance;
        assert!(
            (d - (n - 2.0)).abs() < 4.0 * (2.0 * (n - 2.0)).sqrt(),
            "{d} over {n} pairs"
        );
        assert!(of(EfficiencyModel::Constant).deviance > 5.0 * n);
    }

    /// The law with three pairs off it (1–1 three times, 1–2 half, 2–3
    /// twice the law's efficiency).
    fn off_law(i: u32, j: u32) -> f64 {
        let f = match (i, j) {
            (1, 1) => 3.0,
            (1, 2) => 0.5,
            (2, 3) => 2.0,
            _ => 1.0,
        };
        f * sized(i, j)
    }

    /// Merges off the law on a few pairs: AICc picks the pooled model over
    /// the law, and each of those pairs' pooled efficiency lies between
    /// its own merges per collision and the law's, nearer the truth than
    /// the law; merges on the law: the pooled model gains too little to
    /// be picked in most seeds, and never much likelihood.
    #[test]
    fn aicc_picks_the_pooled_model_where_pairs_leave_the_law() {
        let (mut pooled_on_law, mut seeds) = (0, 0);
        for seed in 0..20 {
            let t = synthetic(off_law, seed);
            let fits = compare(&t);
            assert_eq!(
                fits[0].model,
                EfficiencyModel::Pooled,
                "seed {seed}: {fits:?}"
            );
            let f = &fits[0];
            let (a, _) = f.alpha.unwrap();
            let (kappa, _) = f.kappa.unwrap();
            for p in pair_efficiencies(&t, f.e, a, kappa) {
                let q = &t.pairs[&(p.i, p.j)];
                let own = q.aggregations as f64 / q.active_collisions as f64;
                let (lo, hi) = (own.min(p.law), own.max(p.law));
                assert!(
                    lo * (1.0 - 1e-9) <= p.pooled && p.pooled <= hi * (1.0 + 1e-9),
                    "seed {seed}: pair {}–{}: {} outside [{lo}, {hi}]",
                    p.i,
                    p.j,
                    p.pooled
                );
                if matches!((p.i, p.j), (1, 1) | (1, 2) | (2, 3)) {
                    let truth = off_law(p.i, p.j);
                    assert!(
                        (p.pooled - truth).abs() < (p.law - truth).abs(),
                        "seed {seed}: pair {}–{}: {} against {truth}, the law {}",
                        p.i,
                        p.j,
                        p.pooled,
                        p.law
                    );
                }
            }
            let t = synthetic(sized, seed);
            let fits = compare(&t);
            seeds += 1;
            pooled_on_law += usize::from(fits[0].model == EfficiencyModel::Pooled);
            let pooled = fit(EfficiencyModel::Pooled, &t).unwrap();
            let law = fit(EfficiencyModel::MergedSize, &t).unwrap();
            assert!(
                pooled.log_likelihood <= law.log_likelihood + 3.0,
                "seed {seed}"
            );
        }
        // one parameter more: AICc lets it through on the law's own data
        // about as often as a 2-unit gain by chance (χ²₁ > 2: 16 %)
        assert!(pooled_on_law <= seeds / 3, "{pooled_on_law} of {seeds}");
    }

    /// The rising factorial's two branches agree where they meet, and
    /// its Stirling branch holds where ln Γ would cancel.
    #[test]
    fn the_rising_factorial_is_right_on_both_branches() {
        for (x, n) in [(1e4, 3.0), (1e4, 1e6), (1e4 + 1.0, 17.0)] {
            let direct = ln_gamma(x + n) - ln_gamma(x);
            assert!(
                (ln_rising(x * (1.0 + 1e-12), n) - direct).abs() < 1e-6 * direct.abs().max(1.0)
            );
        }
        // (x)_2 = x (x + 1) at a large x
        let x: f64 = 3.7e12;
        let exact = (x * (x + 1.0)).ln();
        assert!(
            (ln_rising(x, 2.0) - exact).abs() < 1e-9,
            "{}",
            ln_rising(x, 2.0) - exact
        );
    }
}
