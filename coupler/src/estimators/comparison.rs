//! Macro versus micro class numbers at the end of a window [docs/model.md §3].

use schemas::messages::{ClassCount, Comparison, PsdSnapshot};

/// Compares a PSD snapshot of integer classes (pivot k·V0 in cell k) with the
/// micro side's class numbers at the same time.
pub fn compare(snap: &PsdSnapshot, micro: &[ClassCount], v0_m3: f64) -> Comparison {
    let classes = snap
        .numbers
        .len()
        .max(micro.iter().map(|c| c.class as usize).max().unwrap_or(0));
    let mut m = vec![0.0; classes];
    for c in micro {
        m[c.class as usize - 1] = c.count as f64;
    }
    let mut diff = vec![0.0; classes];
    let (mut l1, mut noise) = (0.0, 0.0);
    let mut mu_micro = [0.0; 3];
    for k in 0..classes {
        let macro_n = snap.numbers.get(k).copied().unwrap_or(0.0);
        diff[k] = macro_n - m[k];
        l1 += diff[k].abs();
        noise += m[k].max(1.0).sqrt();
        let x = (k + 1) as f64 * v0_m3;
        mu_micro[0] += m[k];
        mu_micro[1] += m[k] * x;
        mu_micro[2] += m[k] * x * x;
    }
    let rel = |a: f64, b: f64| if b != 0.0 { (a - b) / b } else { 0.0 };
    Comparison {
        window: snap.window,
        t_s: snap.t_s,
        rel_diff_mu0: rel(snap.mu0, mu_micro[0]),
        rel_diff_mu1: rel(snap.mu1_m3, mu_micro[1]),
        rel_diff_mu2: rel(snap.mu2_m6, mu_micro[2]),
        l1_over_poisson: if noise > 0.0 { l1 / noise } else { 0.0 },
        diff_per_class: diff,
    }
}
