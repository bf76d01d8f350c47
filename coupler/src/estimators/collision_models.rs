//! Which shape the bed's collision kernel has: candidate kernels K_ij
//! fitted to the counts by Poisson maximum likelihood and compared by
//! AICc (docs/model.md §2.7).
//!
//! The counts of the class pairs are N_ij ~ Poisson(K_ij X_ij), with X_ij
//! the pair's exposure per bed volume (s/m³, [`PairTally`]). The models:
//!
//! * [`CollisionModel::Shear`], the study's: K_ij = η V0 (i^⅓ + j^⅓)³, one
//!   parameter η (1/s);
//! * [`CollisionModel::Kinetic`], kinetic theory's shape for a granular gas
//!   of one temperature: the rate of a pair goes as σ_ij² √(1/m_i + 1/m_j),
//!   so K_ij = c V0^⅔ (i^⅓ + j^⅓)² √(1/i + 1/j), one scale c (m/s: it
//!   folds in √(8kT/π), the contact value of the radial distribution and
//!   the constants; one g for all pairs);
//! * [`CollisionModel::Power`]: K_ij = a V0 (i^⅓ + j^⅓)^b, two parameters
//!   (b = 3 is the shear kernel, b = 2 a flux through the cross-section);
//! * [`CollisionModel::Free`]: one K_ij per pair, the saturated model, the
//!   ceiling of the likelihood the others are measured against (their
//!   deviance from it is their lack of fit).
//!
//! AICc = −2 ℓ + 2k + 2k(k + 1)/(n − k − 1) over the n pairs with exposure:
//! the lowest is the model the counts support best, with a penalty for
//! each parameter. The free model has k = n and so no finite AICc; it is
//! reported for the deviance only.

use schemas::messages::Interval;

use crate::estimators::tally::{PairTally, Tally};
use crate::stats::incomplete::ln_gamma;
use crate::stats::intervals::poisson_mean;
use crate::stats::likelihood::{aicc, profile_maximum};

/// A candidate collision kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CollisionModel {
    Shear,
    Kinetic,
    Power,
    Free,
}

impl CollisionModel {
    pub const ALL: [CollisionModel; 4] = [
        CollisionModel::Shear,
        CollisionModel::Kinetic,
        CollisionModel::Power,
        CollisionModel::Free,
    ];

    pub fn name(self) -> &'static str {
        match self {
            CollisionModel::Shear => "shear",
            CollisionModel::Kinetic => "kinetic",
            CollisionModel::Power => "power",
            CollisionModel::Free => "free",
        }
    }
}

/// A fitted parameter and its 95 % interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Parameter {
    pub name: &'static str,
    pub value: f64,
    pub ci95: Interval,
}

/// One model fitted to the counts.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelFit {
    pub model: CollisionModel,
    pub parameters: Vec<Parameter>,
    /// ℓ = Σ [N ln μ − μ − ln N!] over the pairs with exposure.
    pub log_likelihood: f64,
    /// The corrected Akaike criterion; infinite where the pairs are too
    /// few for the model's parameters (always for the free model).
    pub aicc: f64,
    /// 2 (ℓ_free − ℓ): the lack of fit against one kernel value a pair.
    pub deviance: f64,
    /// The pairs with exposure (the data points).
    pub pairs: usize,
}

/// The pairs with exposure: (i, j, N_ij, X_ij).
fn data(t: &Tally) -> Vec<(u32, u32, f64, f64)> {
    t.pairs
        .iter()
        .filter(|(_, p)| p.exposure_per_volume > 0.0)
        .map(|(&(i, j), p): (&(u32, u32), &PairTally)| {
            (i, j, p.collisions as f64, p.exposure_per_volume)
        })
        .collect()
}

/// The shear shape V0 (i^⅓ + j^⅓)³ and the kinetic one V0^⅔ (i^⅓ +
/// j^⅓)² √(1/i + 1/j), m³ and m².
fn shape(model: CollisionModel, i: u32, j: u32, v0_m3: f64, b: f64) -> f64 {
    let s = (i as f64).cbrt() + (j as f64).cbrt();
    match model {
        CollisionModel::Shear => v0_m3 * s.powi(3),
        CollisionModel::Kinetic => {
            v0_m3.powf(2.0 / 3.0) * s * s * (1.0 / i as f64 + 1.0 / j as f64).sqrt()
        }
        CollisionModel::Power | CollisionModel::Free => v0_m3 * s.powf(b),
    }
}

/// Σ [N ln μ − μ − ln N!], μ > 0 where N > 0.
fn log_likelihood(points: impl Iterator<Item = (f64, f64)>) -> f64 {
    points
        .map(|(n, mu)| {
            let term = if n > 0.0 { n * mu.ln() } else { 0.0 };
            term - mu - ln_gamma(n + 1.0)
        })
        .sum()
}

/// One scale times a fixed shape: the ML scale ΣN / Σ s X, the expected
/// count per unit scale Σ s X, and ℓ.
fn scale_fit(d: &[(u32, u32, f64, f64)], s: impl Fn(u32, u32) -> f64) -> (f64, f64, f64) {
    let total: f64 = d.iter().map(|p| p.2).sum();
    let expected: f64 = d.iter().map(|&(i, j, _, x)| s(i, j) * x).sum();
    let scale = total / expected;
    let ll = log_likelihood(d.iter().map(|&(i, j, n, x)| (n, scale * s(i, j) * x)));
    (scale, expected, ll)
}

/// The scale's exact (Garwood) 95 % interval: that of the total count's
/// Poisson mean over the expected count per unit scale.
fn scale_interval(d: &[(u32, u32, f64, f64)], expected: f64) -> Interval {
    let total: f64 = d.iter().map(|p| p.2).sum();
    let ci = poisson_mean(total as u64, 0.05);
    Interval {
        lo: ci.lo / expected,
        hi: ci.hi / expected,
    }
}

/// The power kernel a V0 (i^⅓ + j^⅓)^b of pair (i, j), m³/s.
pub fn power_kernel(a: f64, b: f64, v0_m3: f64) -> impl Fn(u32, u32) -> f64 {
    move |i, j| a * shape(CollisionModel::Power, i, j, v0_m3, b)
}

/// The range the power model's exponent is searched in.
pub const POWER_EXPONENT_RANGE: (f64, f64) = (0.0, 8.0);

/// `model` fitted to everything tallied; None without a pair of exposure
/// and collisions.
pub fn fit(model: CollisionModel, t: &Tally, v0_m3: f64) -> Option<ModelFit> {
    let d = data(t);
    let free = saturated(&d)?;
    Some(fit_data(model, &d, free, v0_m3))
}

/// ℓ of the free model (one kernel value a pair); None without a count.
fn saturated(d: &[(u32, u32, f64, f64)]) -> Option<f64> {
    let total: f64 = d.iter().map(|p| p.2).sum();
    (total > 0.0).then(|| log_likelihood(d.iter().map(|&(_, _, c, _)| (c, c))))
}

/// `model` fitted to the pairs `d`, whose free model has ℓ = `free`.
fn fit_data(model: CollisionModel, d: &[(u32, u32, f64, f64)], free: f64, v0_m3: f64) -> ModelFit {
    let n = d.len();
    let (parameters, ll) = match model {
        CollisionModel::Shear | CollisionModel::Kinetic => {
            let (scale, expected, ll) = scale_fit(d, |i, j| shape(model, i, j, v0_m3, 3.0));
            let name = if model == CollisionModel::Shear {
                "eta_per_s"
            } else {
                "c_m_per_s"
            };
            (
                vec![Parameter {
                    name,
                    value: scale,
                    ci95: scale_interval(d, expected),
                }],
                ll,
            )
        }
        CollisionModel::Power => {
            let (lo, hi) = POWER_EXPONENT_RANGE;
            let at = |b: f64| scale_fit(d, |i, j| shape(model, i, j, v0_m3, b));
            let (b, ll, b_ci) = profile_maximum(|b| at(b).2, lo, hi, 1e-6);
            let (a, expected, _) = at(b);
            (
                vec![
                    Parameter {
                        name: "a_per_s",
                        value: a,
                        ci95: scale_interval(d, expected),
                    },
                    Parameter {
                        name: "b",
                        value: b,
                        ci95: b_ci,
                    },
                ],
                ll,
            )
        }
        CollisionModel::Free => (Vec::new(), free),
    };
    let k = match model {
        CollisionModel::Free => n,
        _ => parameters.len(),
    };
    ModelFit {
        model,
        parameters,
        log_likelihood: ll,
        aicc: aicc(-2.0 * ll, k, n),
        deviance: 2.0 * (free - ll),
        pairs: n,
    }
}

/// Every model fitted, the lowest AICc first (the free model, with none,
/// last).
pub fn compare(t: &Tally, v0_m3: f64) -> Vec<ModelFit> {
    let d = data(t);
    let Some(free) = saturated(&d) else {
        return Vec::new();
    };
    let mut fits: Vec<ModelFit> = CollisionModel::ALL
        .iter()
        .map(|&m| fit_data(m, &d, free, v0_m3))
        .collect();
    fits.sort_by(|a, b| a.aicc.total_cmp(&b.aicc));
    fits
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Poisson};

    const V0: f64 = 5.236e-10;

    /// A tally of 10 classes, class i holding ∝ 1/i particles, the pairs'
    /// exposures ∝ N_i N_j, and counts drawn from `truth` (K_ij in m³/s)
    /// so that about `total` collisions are counted.
    fn synthetic(truth: impl Fn(u32, u32) -> f64, total: f64, seed: u64) -> Tally {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let classes = 10u32;
        let raw: Vec<((u32, u32), f64)> = (1..=classes)
            .flat_map(|i| (i..=classes).map(move |j| (i, j)))
            .map(|(i, j)| ((i, j), 1.0 / (i * j) as f64))
            .collect();
        let norm: f64 = raw.iter().map(|&((i, j), x)| truth(i, j) * x).sum();
        let mut t = Tally::default();
        for ((i, j), x) in raw {
            let x = x * total / norm;
            let mean = truth(i, j) * x;
            let n = Poisson::new(mean).unwrap().sample(&mut rng) as u64;
            let p = t.pairs.entry((i, j)).or_default();
            p.collisions = n;
            p.exposure_per_volume = x;
            t.collisions += n;
        }
        t.windows = 1;
        t
    }

    fn shear(i: u32, j: u32) -> f64 {
        300.0 * shape(CollisionModel::Shear, i, j, V0, 3.0)
    }

    fn kinetic(i: u32, j: u32) -> f64 {
        0.5 * shape(CollisionModel::Kinetic, i, j, V0, 3.0)
    }

    fn power(i: u32, j: u32) -> f64 {
        300.0 * shape(CollisionModel::Power, i, j, V0, 2.4)
    }

    fn best(t: &Tally) -> CollisionModel {
        compare(t, V0)[0].model
    }

    /// Over 200 seeds, each one-scale model's 95 % interval covers its
    /// true scale in 91–99 % of them (binomial sd 1.5 % about 95 %).
    #[test]
    fn the_scale_intervals_cover_the_truth_at_their_level() {
        for (model, truth, value) in [
            (CollisionModel::Shear, shear as fn(u32, u32) -> f64, 300.0),
            (CollisionModel::Kinetic, kinetic, 0.5),
        ] {
            let covered = (0..200)
                .filter(|&seed| {
                    let p = fit(model, &synthetic(truth, 5e4, seed), V0)
                        .unwrap()
                        .parameters[0];
                    p.ci95.lo <= value && value <= p.ci95.hi
                })
                .count();
            assert!(
                (182..=198).contains(&covered),
                "{model:?}: {covered} of 200"
            );
        }
    }

    /// With 10⁵ collisions, AICc picks the model the counts came from:
    /// the shear kernel over the kinetic shape and the power law (which
    /// holds it at b = 3, one parameter more), the kinetic shape, and the
    /// power law at b = 2.4 (whose exponent interval covers 2.4).
    #[test]
    fn aicc_picks_the_kernel_the_counts_came_from() {
        for seed in 0..20 {
            let t = synthetic(kinetic, 1e5, seed);
            assert_eq!(best(&t), CollisionModel::Kinetic, "seed {seed}");
            let t = synthetic(power, 1e5, seed);
            assert_eq!(best(&t), CollisionModel::Power, "seed {seed}");
            let b = fit(CollisionModel::Power, &t, V0).unwrap().parameters[1];
            assert!(
                (b.value - 2.4).abs() < 0.1 && b.ci95.lo < b.value && b.value < b.ci95.hi,
                "seed {seed}: {b:?}"
            );
        }
        // the shear kernel is nested in the power law: AICc's penalty
        // prefers it unless b's likelihood gain beats 2 (χ²₁ > 2: 16 % of
        // seeds by chance), so most seeds, not all
        let shear_best = (0..50)
            .filter(|&seed| best(&synthetic(shear, 1e5, seed)) == CollisionModel::Shear)
            .count();
        assert!(shear_best >= 35, "{shear_best} of 50");
        // and never the kinetic shape
        for seed in 0..50 {
            let f = compare(&synthetic(shear, 1e5, seed), V0);
            let rank = |m| f.iter().position(|x| x.model == m).unwrap();
            assert!(
                rank(CollisionModel::Kinetic) > rank(CollisionModel::Shear),
                "seed {seed}"
            );
        }
    }

    /// The free model's likelihood is the ceiling: every other model's
    /// deviance from it is ≥ 0, and a right model's is about its degrees of
    /// freedom (n − k, χ² mean), a wrong one's far above.
    #[test]
    fn the_free_model_is_the_likelihoods_ceiling() {
        let t = synthetic(shear, 1e5, 7);
        let fits = compare(&t, V0);
        let of = |m| fits.iter().find(|f| f.model == m).unwrap();
        for f in &fits {
            assert!(f.deviance >= -1e-9, "{f:?}");
        }
        assert!(of(CollisionModel::Free).deviance.abs() < 1e-9);
        assert!(of(CollisionModel::Free).aicc.is_infinite());
        let n = of(CollisionModel::Shear).pairs as f64;
        // χ²(54) has sd √108 ≈ 10.4: within 4 sd
        assert!(
            (of(CollisionModel::Shear).deviance - (n - 1.0)).abs() < 4.0 * (2.0 * (n - 1.0)).sqrt(),
            "{:?}",
            of(CollisionModel::Shear)
        );
        assert!(of(CollisionModel::Kinetic).deviance > 10.0 * n);
    }

    #[test]
    fn no_counts_no_fit() {
        assert!(fit(CollisionModel::Shear, &Tally::default(), V0).is_none());
    }
}
