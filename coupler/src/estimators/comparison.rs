//! Macro versus micro class numbers at the end of a window [docs/model.md §3].

use schemas::messages::{ClassCount, Comparison, PsdSnapshot};

/// Compares a PSD snapshot of integer classes (pivot k·V0 in cell k) with the
/// micro side's class numbers at the same time.
pub fn compare(snap: &PsdSnapshot, micro: &[ClassCount], v0_m3: f64) -> Comparison {
    let m = counts_by_class(&snap.numbers, micro);
    let diff: Vec<f64> = (0..m.len())
        .map(|k| snap.numbers.get(k).copied().unwrap_or(0.0) - m[k])
        .collect();
    let mut mu_micro = [0.0; 3];
    for (k, n) in m.iter().enumerate() {
        let x = (k + 1) as f64 * v0_m3;
        mu_micro[0] += n;
        mu_micro[1] += n * x;
        mu_micro[2] += n * x * x;
    }
    let rel = |a: f64, b: f64| if b != 0.0 { (a - b) / b } else { 0.0 };
    Comparison {
        window: snap.window,
        t_s: snap.t_s,
        rel_diff_mu0: rel(snap.mu0, mu_micro[0]),
        rel_diff_mu1: rel(snap.mu1_m3, mu_micro[1]),
        rel_diff_mu2: rel(snap.mu2_m6, mu_micro[2]),
        l1_over_poisson: l1_of(&snap.numbers, &m),
        diff_per_class: diff,
    }
}

/// The micro side's counts by class (index class − 1), over the classes
/// of `numbers` and of `micro`, whichever reach further.
fn counts_by_class(numbers: &[f64], micro: &[ClassCount]) -> Vec<f64> {
    let classes = numbers
        .len()
        .max(micro.iter().map(|c| c.class as usize).max().unwrap_or(0));
    let mut m = vec![0.0; classes];
    for c in micro {
        m[c.class as usize - 1] = c.count as f64;
    }
    m
}

/// Σ_k |numbers_k − N_k| / Σ_k √max(N_k, 1) over the classes of either
/// (`numbers` by class, index class − 1; N_k the micro side's counts):
/// the distance `/coupler/comparison` carries, for any distribution held
/// against the micro side's (a PBE's, or another seed's DPM).
pub fn l1_over_poisson(numbers: &[f64], micro: &[ClassCount]) -> f64 {
    l1_of(numbers, &counts_by_class(numbers, micro))
}

/// [`l1_over_poisson`] of `numbers` against the counts `m` by class.
fn l1_of(numbers: &[f64], m: &[f64]) -> f64 {
    let (mut l1, mut noise) = (0.0, 0.0);
    for (k, n) in m.iter().enumerate() {
        l1 += (numbers.get(k).copied().unwrap_or(0.0) - n).abs();
        noise += n.max(1.0).sqrt();
    }
    if noise > 0.0 { l1 / noise } else { 0.0 }
}
