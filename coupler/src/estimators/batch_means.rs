//! An interval for η that holds when collisions are correlated: batch
//! means over the statistics windows.
//!
//! The cumulative ML estimate η̂ = Σ N_k / Σ E_k (N_k the collisions of
//! window k, E_k = Σ_ij K_ij ∫N_i N_j dt / V its expected collisions per
//! unit η) is the E-weighted mean of the windows' own estimates
//! η_k = N_k / E_k. Its variance, estimated from their scatter,
//!
//! ```text
//! var(η̂) ≈ n/(n − 1) Σ_k (E_k/ΣE)² (η_k − η̂)²
//! ```
//!
//! does not assume Poisson counts. In a fluidized bed collisions come in
//! bursts (bubbles, clusters), so window-to-window scatter is far above the
//! Poisson level and the exact Poisson interval is too narrow; in the
//! well-mixed scene both agree. The interval is η̂ ± t_{0.975, n−1} √var.

use schemas::messages::Interval;

/// Windows needed before the scatter says anything.
pub const MIN_WINDOWS: usize = 3;

/// The batch-means 95 % interval of η̂ from `(N_k, E_k)` per window, or
/// `None` with fewer than [`MIN_WINDOWS`] windows with E_k > 0.
pub fn eta_batch_ci95(windows: &[(u64, f64)]) -> Option<Interval> {
    let w: Vec<(f64, f64)> = windows
        .iter()
        .filter(|(_, e)| *e > 0.0)
        .map(|&(n, e)| (n as f64, e))
        .collect();
    let n = w.len();
    if n < MIN_WINDOWS {
        return None;
    }
    let (sn, se): (f64, f64) = w.iter().fold((0.0, 0.0), |a, (c, e)| (a.0 + c, a.1 + e));
    let eta = sn / se;
    let var = n as f64 / (n as f64 - 1.0)
        * w.iter()
            .map(|(c, e)| (e / se).powi(2) * (c / e - eta).powi(2))
            .sum::<f64>();
    let t = crate::stats::intervals::student_t_two_sided(n as f64 - 1.0, 0.05);
    let half = t * var.sqrt();
    Some(Interval {
        lo: (eta - half).max(0.0),
        hi: eta + half,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Gamma, Poisson};
    use rand_pcg::Pcg64;

    #[test]
    fn identical_windows_give_a_point_and_too_few_give_none() {
        let i = eta_batch_ci95(&[(100, 2.0), (100, 2.0), (100, 2.0)]).unwrap();
        assert_eq!((i.lo, i.hi), (50.0, 50.0));
        assert!(eta_batch_ci95(&[(100, 2.0), (90, 2.0)]).is_none());
    }

    /// Overdispersed counts (each window's rate drawn from a gamma around
    /// η, then Poisson): the batch-means interval covers η in ~95 % of
    /// 2000 runs of 10 windows, where the Poisson interval would not.
    #[test]
    fn batch_means_cover_eta_under_overdispersion() {
        let mut rng = Pcg64::seed_from_u64(9);
        let eta = 150.0;
        let gamma = Gamma::new(25.0, eta / 25.0).unwrap(); // 20 % scatter of the rate
        let (mut covered, mut poisson_covered, runs) = (0, 0, 2000);
        for _ in 0..runs {
            let windows: Vec<(u64, f64)> = (0..10)
                .map(|k| {
                    let e = 20.0 + 5.0 * k as f64;
                    let rate: f64 = gamma.sample(&mut rng);
                    let n = Poisson::new(rate * e).unwrap().sample(&mut rng) as u64;
                    (n, e)
                })
                .collect();
            let i = eta_batch_ci95(&windows).unwrap();
            covered += usize::from(i.lo <= eta && eta <= i.hi);
            let (sn, se) = windows
                .iter()
                .fold((0u64, 0.0), |a, w| (a.0 + w.0, a.1 + w.1));
            let p = crate::stats::intervals::poisson_mean(sn, 0.05);
            poisson_covered += usize::from(p.lo / se <= eta && eta <= p.hi / se);
        }
        let share = covered as f64 / runs as f64;
        let poisson_share = poisson_covered as f64 / runs as f64;
        eprintln!("overdispersed: batch means cover {share}, Poisson {poisson_share}");
        // binomial sd at 95 % over 2000 runs: 0.5 %; the weights make the
        // t-interval approximate, hence the band
        assert!((0.92..0.98).contains(&share), "batch means cover {share}");
        assert!(
            poisson_share < 0.6,
            "the Poisson interval covers {poisson_share}"
        );
    }
}
