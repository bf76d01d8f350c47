//! Shared helpers of micro-dpm's integration tests: a claim held over an
//! ensemble of seeds.

/// The mean and the standard error of the mean of `xs`.
pub fn mean_and_se(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

/// `xs` (relative deviations, one per seed) lie within `tolerance` of 0
/// for their mean ± 2 standard errors; `context` goes with the message.
pub fn assert_ensemble_within(what: &str, xs: &[f64], tolerance: f64, context: &str) {
    let (mean, se) = mean_and_se(xs);
    eprintln!(
        "{what}: {:+.2} % ± {:.2} % (standard error) over {} seeds {xs:?}{context}",
        100.0 * mean,
        100.0 * se,
        xs.len()
    );
    assert!(
        mean.abs() + 2.0 * se < tolerance,
        "{what}: {:+.2} % ± {:.2} % over {} seeds, against ±{:.0} %{context}",
        100.0 * mean,
        100.0 * se,
        xs.len(),
        100.0 * tolerance
    );
}
