//! Whether a burst of the micro side is what the model it was paused on
//! predicts: the test of the `bursts` policy [docs/model.md §3.1].
//!
//! At a pause the coupler keeps a [`Reference`]: the windows' own
//! η_k = N_k / E_k (N_k the collisions of window k, E_k its expected
//! collisions per unit η) and the K0(t) it feeds with that K0's interval.
//! After the next burst of m windows it asks two things:
//!
//! * η: is the burst's pooled η_b = ΣN / ΣE inside the 95 % prediction
//!   interval of m new windows, η̂ ± t_{0.975, n−1} s √(1/m + 1/n)
//!   (η̂ the reference's pooled η, s the sample deviation of its n window
//!   values)? The window-to-window scatter, not the Poisson noise, sets
//!   the width, as in the batch-means interval of η.
//! * K0, for each burst window with aggregation on: does the window's own
//!   Clopper–Pearson interval meet the reference's K0(t) at the window's
//!   middle, widened by the reference's relative interval?
//!
//! A burst that answers no to either is a drift: the micro side keeps
//! running, and each further block of m windows is judged against the
//! windows before it, until one is predicted again.

use schemas::messages::{Interval, K0Model, KernelUpdate};

use crate::estimators::batch_means::MIN_WINDOWS;
use crate::estimators::convergence::relative_half_width;

/// What a burst is judged against.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    /// Pooled η over the windows before the burst, 1/s.
    pub eta_per_s: f64,
    /// Sample standard deviation of those windows' own η_k, 1/s.
    pub eta_window_sd: f64,
    /// Windows (with E_k > 0) it stands on.
    pub windows: usize,
    /// The K0(t) fed when the micro side paused.
    pub k0: K0Model,
    /// Relative half-width of that K0's 95 % interval.
    pub k0_rel: f64,
}

/// The verdict on a burst.
#[derive(Debug, Clone, PartialEq)]
pub struct BurstVerdict {
    /// The burst is what the reference predicts.
    pub predicted: bool,
    /// Each test with its numbers, in words.
    pub reason: String,
}

impl Reference {
    /// From the windows' `(N_k, E_k)` so far and the update fed at the
    /// pause; `None` with fewer than [`MIN_WINDOWS`] windows with E_k > 0.
    pub fn new(windows: &[(u64, f64)], fed: &KernelUpdate) -> Option<Self> {
        let etas: Vec<f64> = windows
            .iter()
            .filter(|(_, e)| *e > 0.0)
            .map(|&(n, e)| n as f64 / e)
            .collect();
        let n = etas.len();
        if n < MIN_WINDOWS {
            return None;
        }
        let (sn, se) = pooled(windows);
        let mean = etas.iter().sum::<f64>() / n as f64;
        let var = etas.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n as f64 - 1.0);
        Some(Reference {
            eta_per_s: sn / se,
            eta_window_sd: var.sqrt(),
            windows: n,
            k0: fed.k0,
            k0_rel: relative_half_width(fed.k0_ci95.lo, fed.k0_ci95.hi),
        })
    }

    /// The 95 % prediction interval of the pooled η of `m` new windows.
    pub fn eta_prediction(&self, m: usize) -> Interval {
        let n = self.windows as f64;
        let t = crate::stats::intervals::student_t_two_sided(n - 1.0, 0.05);
        let half = t * self.eta_window_sd * (1.0 / m.max(1) as f64 + 1.0 / n).sqrt();
        Interval {
            lo: (self.eta_per_s - half).max(0.0),
            hi: self.eta_per_s + half,
        }
    }

    /// Judges a burst: its windows' `(N_k, E_k)` and their kernel updates
    /// (for each window's own K0 interval); aggregation is on from
    /// `aggregation_from_s`.
    pub fn judge(
        &self,
        burst: &[(u64, f64)],
        updates: &[KernelUpdate],
        aggregation_from_s: f64,
    ) -> BurstVerdict {
        let mut parts = Vec::new();
        let (sn, se) = pooled(burst);
        let m = burst.iter().filter(|(_, e)| *e > 0.0).count();
        let eta_ok = if se > 0.0 {
            let eta_b = sn / se;
            let p = self.eta_prediction(m);
            let ok = p.lo <= eta_b && eta_b <= p.hi;
            parts.push(format!(
                "η over the burst {eta_b:.4} 1/s {} its prediction [{:.4}, {:.4}] from {} windows",
                if ok { "inside" } else { "outside" },
                p.lo,
                p.hi,
                self.windows
            ));
            ok
        } else {
            parts.push("η: the burst saw no exposure".into());
            true
        };
        let mut k0_ok = true;
        for u in updates
            .iter()
            .filter(|u| u.t0_s >= aggregation_from_s - 1e-12)
        {
            let t = 0.5 * (u.t0_s + u.t1_s);
            let k = self.k0.at(t);
            let (lo, hi) = (k * (1.0 - self.k0_rel), k * (1.0 + self.k0_rel));
            let w = u.k0_window_ci95;
            let meets = w.lo <= hi && lo <= w.hi;
            if !meets {
                k0_ok = false;
            }
            parts.push(format!(
                "K0 in window {} [{:.4e}, {:.4e}] {} the model's [{lo:.4e}, {hi:.4e}]",
                u.window,
                w.lo,
                w.hi,
                if meets { "meets" } else { "misses" }
            ));
        }
        BurstVerdict {
            predicted: eta_ok && k0_ok,
            reason: parts.join("; "),
        }
    }
}

/// ΣN and ΣE over the windows with E > 0.
fn pooled(windows: &[(u64, f64)]) -> (f64, f64) {
    windows
        .iter()
        .filter(|(_, e)| *e > 0.0)
        .fold((0.0, 0.0), |a, &(n, e)| (a.0 + n as f64, a.1 + e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Gamma, Poisson};
    use rand_pcg::Pcg64;

    fn fed(k0: f64, k0_half: f64) -> KernelUpdate {
        crate::estimators::convergence::tests::update(9, 0.0, 0.0, k0, k0_half, 100)
    }

    fn window_update(window: u32, lo: f64, hi: f64) -> KernelUpdate {
        let mut u = fed(0.0, 0.0);
        u.window = window;
        u.t0_s = window as f64;
        u.t1_s = window as f64 + 1.0;
        u.k0_window_ci95 = Interval { lo, hi };
        u
    }

    /// Overdispersed windows (rate drawn from a gamma around η, then
    /// Poisson, as in a bed): a burst from the same η is flagged in about
    /// 5 % of 4000 trials (the prediction interval's level), a burst at
    /// 2 η in nearly all (its half-width here is ~0.37 η: eight windows of
    /// 20 % scatter, two in the burst).
    #[test]
    fn a_burst_from_the_same_eta_passes_and_a_drifted_one_does_not() {
        let mut rng = Pcg64::seed_from_u64(5);
        let eta = 700.0;
        let gamma = Gamma::new(25.0, 1.0 / 25.0).unwrap(); // 20 % scatter
        let draw = |rng: &mut Pcg64, scale: f64| -> (u64, f64) {
            let e = 1.0e4;
            let r: f64 = gamma.sample(rng);
            let n = Poisson::new(scale * eta * r * e).unwrap().sample(rng) as u64;
            (n, e)
        };
        let (mut false_alarms, mut caught, trials) = (0, 0, 4000);
        for _ in 0..trials {
            let before: Vec<(u64, f64)> = (0..8).map(|_| draw(&mut rng, 1.0)).collect();
            let r = Reference::new(&before, &fed(0.0, 0.0)).unwrap();
            let same: Vec<(u64, f64)> = (0..2).map(|_| draw(&mut rng, 1.0)).collect();
            if !r.judge(&same, &[], f64::INFINITY).predicted {
                false_alarms += 1;
            }
            let drifted: Vec<(u64, f64)> = (0..2).map(|_| draw(&mut rng, 2.0)).collect();
            if !r.judge(&drifted, &[], f64::INFINITY).predicted {
                caught += 1;
            }
        }
        let rate = false_alarms as f64 / trials as f64;
        // binomial sd of the rate at 5 % over 4000 trials: 0.34 %
        assert!((0.035..0.065).contains(&rate), "false alarms {rate}");
        assert!(caught as f64 / trials as f64 > 0.97, "caught {caught}");
    }

    /// Too few windows give no reference; the prediction narrows with
    /// more burst windows and more reference windows.
    #[test]
    fn the_prediction_narrows_with_windows() {
        assert!(Reference::new(&[(10, 1.0), (12, 1.0)], &fed(0.0, 0.0)).is_none());
        let w = [(100, 1.0), (110, 1.0), (90, 1.0), (105, 1.0), (95, 1.0)];
        let r = Reference::new(&w, &fed(0.0, 0.0)).unwrap();
        assert_eq!(r.eta_per_s, 100.0);
        let width = |i: Interval| i.hi - i.lo;
        assert!(width(r.eta_prediction(4)) < width(r.eta_prediction(1)));
        let more: Vec<(u64, f64)> = w.iter().chain(w.iter()).copied().collect();
        let r2 = Reference::new(&more, &fed(0.0, 0.0)).unwrap();
        assert!(width(r2.eta_prediction(2)) < width(r.eta_prediction(2)));
    }

    /// K0: a window whose own interval misses the model's (K0 = 1e-3
    /// ± 10 %) is a drift and says which window; one that meets it is not;
    /// windows before aggregation are not judged.
    #[test]
    fn a_window_whose_k0_misses_the_model_is_a_drift() {
        let w = [(100, 1.0), (110, 1.0), (90, 1.0)];
        let r = Reference::new(&w, &fed(1e-3, 1e-4)).unwrap();
        let burst = [(100, 1.0)];
        let v = r.judge(&burst, &[window_update(10, 1.05e-3, 1.3e-3)], 0.0);
        assert!(v.predicted, "{}", v.reason);
        let v = r.judge(&burst, &[window_update(11, 1.2e-3, 1.5e-3)], 0.0);
        assert!(!v.predicted && v.reason.contains("window 11") && v.reason.contains("misses"));
        let v = r.judge(&burst, &[window_update(11, 1.2e-3, 1.5e-3)], 20.0);
        assert!(v.predicted, "{}", v.reason);
    }
}
