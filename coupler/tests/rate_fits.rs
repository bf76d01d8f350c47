//! The aggregation-rate fits [T6.2] on Poisson-noised counts.

use coupler::estimators::rate_fit::{Choice, choose, fit_all};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use schemas::messages::{K0Kind, K0Model};

/// Knuth's multiplication method; fine for the means used here (< 100).
fn poisson(rng: &mut Pcg64, mean: f64) -> f64 {
    let limit = (-mean).exp();
    let (mut p, mut k) = (1.0, 0u32);
    loop {
        p *= rng.random::<f64>();
        if p <= limit {
            return k as f64;
        }
        k += 1;
    }
}

/// Aggregations per 1 s window from 3 s to 30 s, as in the study.
fn counts(truth: K0Model, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let mut rng = Pcg64::seed_from_u64(seed);
    let t: Vec<f64> = (0..27).map(|k| 3.5 + k as f64).collect();
    let y = t.iter().map(|&t| poisson(&mut rng, truth.at(t))).collect();
    (t, y)
}

#[test]
fn on_noisy_counts_the_chosen_form_is_the_true_one_in_most_seeds() {
    let truths = [
        K0Model {
            kind: K0Kind::Linear,
            coefficients: [50.0, -1.2, 0.0],
        },
        K0Model {
            kind: K0Kind::Quadratic,
            coefficients: [60.0, -4.0, 0.1],
        },
        K0Model {
            kind: K0Kind::Exponential,
            coefficients: [80.0, -0.1, 0.0],
        },
    ];
    let seeds = 300;
    for truth in truths {
        let mut aicc_right = 0;
        let mut study_right = 0;
        for seed in 0..seeds {
            let (t, y) = counts(truth, seed);
            let fits = fit_all(&t, &y);
            assert_eq!(fits.len(), 3);
            if choose(&fits, t.len(), Choice::Aicc).unwrap().model.kind == truth.kind {
                aicc_right += 1;
            }
            if choose(&fits, t.len(), Choice::SmallestError)
                .unwrap()
                .model
                .kind
                == truth.kind
            {
                study_right += 1;
            }
        }
        let (a, s) = (
            aicc_right as f64 / seeds as f64,
            study_right as f64 / seeds as f64,
        );
        eprintln!(
            "{:?}: AICc picks it in {:.0} %, smallest error in {:.0} %",
            truth.kind,
            100.0 * a,
            100.0 * s
        );
        assert!(a > 0.6, "{:?}: AICc right in {a}", truth.kind);
        if truth.kind == K0Kind::Linear {
            // the quadratic contains the line: the study's rule never picks the line
            assert_eq!(study_right, 0);
        }
    }
}
