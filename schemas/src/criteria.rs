//! Initial class tables by criterion [docs/model.md §4]: N_i ∝ i^(−k/3) over I
//! classes (k = 0 equal number, 1 equal length, 2 equal surface, 3 equal
//! volume per class), rounded by largest remainder so that Σ N_i = N0.

use serde::Deserialize;

/// The four criteria of the study.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Criterion {
    EqualNumber,
    EqualLength,
    EqualSurface,
    EqualVolume,
}

impl Criterion {
    pub const ALL: [Criterion; 4] = [
        Criterion::EqualNumber,
        Criterion::EqualLength,
        Criterion::EqualSurface,
        Criterion::EqualVolume,
    ];

    /// k of N_i ∝ i^(−k/3).
    pub fn k(self) -> u32 {
        self as u32
    }

    pub fn name(self) -> &'static str {
        [
            "equal-number",
            "equal-length",
            "equal-surface",
            "equal-volume",
        ][self as usize]
    }

    /// The class table for `n0` particles over `classes` classes.
    pub fn counts(self, n0: u64, classes: usize) -> Vec<u64> {
        criterion_counts(n0, classes, self.k())
    }
}

/// N_i ∝ i^(−k/3) over `classes` classes, rounded by largest remainder so
/// that Σ N_i = n0 (ties go to the smaller class).
pub fn criterion_counts(n0: u64, classes: usize, k: u32) -> Vec<u64> {
    let w: Vec<f64> = (1..=classes)
        .map(|i| (i as f64).powf(-(k as f64) / 3.0))
        .collect();
    largest_remainder(n0, &w)
}

/// Splits `n0` in proportion to `weights`, by largest remainder.
pub fn largest_remainder(n0: u64, weights: &[f64]) -> Vec<u64> {
    let total: f64 = weights.iter().sum();
    let quotas: Vec<f64> = weights.iter().map(|w| n0 as f64 * w / total).collect();
    let mut counts: Vec<u64> = quotas.iter().map(|q| q.floor() as u64).collect();
    let mut order: Vec<usize> = (0..weights.len()).collect();
    order.sort_by(|&a, &b| {
        let (fa, fb) = (quotas[a] - quotas[a].floor(), quotas[b] - quotas[b].floor());
        fb.total_cmp(&fa).then(a.cmp(&b))
    });
    let missing = n0 - counts.iter().sum::<u64>();
    for &i in order.iter().take(missing as usize) {
        counts[i] += 1;
    }
    counts
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Scene;

    #[test]
    fn largest_remainder_keeps_the_total_and_follows_the_weights() {
        for c in Criterion::ALL {
            for (n0, classes) in [(5000, 5), (10000, 10), (15000, 15), (7, 3)] {
                let n = c.counts(n0, classes);
                assert_eq!(n.iter().sum::<u64>(), n0);
                let w: Vec<f64> = (1..=classes)
                    .map(|i| (i as f64).powf(-(c.k() as f64) / 3.0))
                    .collect();
                let total: f64 = w.iter().sum();
                for (ni, wi) in n.iter().zip(&w) {
                    assert!(
                        (*ni as f64 - n0 as f64 * wi / total).abs() < 1.0,
                        "{c:?} {n:?}"
                    );
                }
            }
        }
        assert_eq!(Criterion::EqualNumber.counts(5000, 5), vec![1000; 5]);
    }

    #[test]
    fn a_scene_can_give_its_table_by_criterion() {
        let base = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../scenes/quickstart.toml"
        ))
        .unwrap();
        let text = base.replace(
            "initial_counts = [400, 400, 400, 400, 400]",
            "criterion = \"equal-volume\"\nn0 = 2000\nclasses = 5",
        );
        let scene = Scene::from_toml("t", &text).unwrap();
        // N_i ∝ 1/i over 5 classes, 2000 in all: 875.9, 438.0, 292.0,
        // 219.0, 175.2 by hand, the four largest remainders rounded up
        assert_eq!(scene.particles.initial_counts, [876, 438, 292, 219, 175]);
        // and the same table given by hand passes the check
        let counts = format!("{:?}", scene.particles.initial_counts);
        let text = base.replace(
            "initial_counts = [400, 400, 400, 400, 400]",
            &format!("initial_counts = {counts}\ncriterion = \"equal-volume\""),
        );
        assert!(Scene::from_toml("t", &text).is_ok());
    }
}
