//! When the micro side has told the macro side enough: the test of the
//! `until-converged` policy [docs/model.md §3.1].
//!
//! After each window the coupler asks whether every estimate the macro
//! side will go on with is known to within a relative `within` (the
//! scene's `coupler.converged_within`):
//!
//! * η: the half-width of its batch-means 95 % interval (the window-to-
//!   window scatter, which holds when collisions come in bursts) over its
//!   midpoint (η itself),
//!   once [`MIN_WINDOWS`] windows are in;
//! * K0, when the scene aggregates: at least [`MIN_AGGREGATION_WINDOWS`]
//!   windows with aggregation on (the rate fits need four), at least one
//!   aggregation, and the half-width of the efficiency's Clopper–Pearson
//!   95 % interval over its midpoint;
//! * with `k0_feed = "fitted"` (K0(t) extrapolated after the stop): the
//!   chosen form the same over the last [`STEADY_WINDOWS`] windows and the
//!   fed K0 at the scene's end moved by no more than `within` since the
//!   window before.
//!
//! Each verdict comes with its reason in words, for the recording.

use schemas::messages::{K0Feed, K0Kind, KernelUpdate};

use crate::estimators::batch_means::MIN_WINDOWS;

/// Windows with aggregation on before K0 is judged.
pub const MIN_AGGREGATION_WINDOWS: u32 = 4;
/// Windows the chosen rate fit must keep its form over.
pub const STEADY_WINDOWS: usize = 3;

/// The verdict on one window.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// Every estimate is within the tolerance: the micro side may stop.
    pub converged: bool,
    /// What each estimate's interval is, against what is wanted.
    pub reason: String,
}

/// The test, fed every kernel update in order.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Convergence {
    within: f64,
    aggregation_from_s: f64,
    end_s: f64,
    windows: u32,
    aggregation_windows: u32,
    /// The chosen form of the rate fit over the last windows.
    chosen: Vec<K0Kind>,
    /// The fed K0 at the scene's end after the window before.
    k0_at_end: Option<f64>,
}

/// The half-width of `[lo, hi]` over its midpoint (∞ for an interval at
/// or below 0). The midpoint, not the fed value: a fitted K0(t) at the
/// window's end need not be the centre of the cumulative efficiency's
/// interval, whose width is what says how well K0 is known.
pub fn relative_half_width(lo: f64, hi: f64) -> f64 {
    if hi + lo > 0.0 {
        (hi - lo) / (hi + lo)
    } else {
        f64::INFINITY
    }
}

fn percent(x: f64) -> String {
    if x.is_finite() {
        format!("±{:.1} %", 100.0 * x)
    } else {
        "unbounded".into()
    }
}

impl Convergence {
    /// `within`: the relative half-width wanted of every interval (0.1 for
    /// ±10 %); aggregation from `aggregation_from_s` to the scene's end
    /// `end_s`.
    pub fn new(within: f64, aggregation_from_s: f64, end_s: f64) -> Self {
        Convergence {
            within,
            aggregation_from_s,
            end_s,
            windows: 0,
            aggregation_windows: 0,
            chosen: Vec::new(),
            k0_at_end: None,
        }
    }

    fn aggregates(&self) -> bool {
        self.aggregation_from_s < self.end_s
    }

    /// Judges the estimates after window `u.window`.
    pub fn judge(&mut self, u: &KernelUpdate) -> Verdict {
        self.windows += 1;
        let on = u.t0_s >= self.aggregation_from_s - 1e-12;
        if on {
            self.aggregation_windows += 1;
        }
        let want = percent(self.within);
        let mut parts = Vec::new();

        let eta_rel = relative_half_width(u.eta_batch_ci95.lo, u.eta_batch_ci95.hi);
        let eta_ok = self.windows as usize >= MIN_WINDOWS && eta_rel <= self.within;
        if (self.windows as usize) < MIN_WINDOWS {
            parts.push(format!(
                "η: {} of the {MIN_WINDOWS} windows its batch-means interval needs",
                self.windows
            ));
        } else {
            parts.push(format!(
                "η = {:.4} 1/s {} (batch means over {} windows; wanted {want})",
                u.eta_per_s,
                percent(eta_rel),
                self.windows
            ));
        }

        let k0_ok = if !self.aggregates() {
            true
        } else if self.aggregation_windows < MIN_AGGREGATION_WINDOWS {
            parts.push(format!(
                "K0: {} of the {MIN_AGGREGATION_WINDOWS} windows with aggregation it needs",
                self.aggregation_windows
            ));
            false
        } else if u.aggregations == 0 {
            parts.push("K0: no aggregation yet".into());
            false
        } else {
            let k0 = u.k0.at(u.t1_s);
            let fed_rel = relative_half_width(u.k0_ci95.lo, u.k0_ci95.hi);
            let mut ok = fed_rel <= self.within;
            parts.push(format!(
                "K0 = {k0:.4e} {} ({} aggregations; wanted {want})",
                percent(fed_rel),
                u.aggregations
            ));
            if u.k0_feed == K0Feed::Fitted {
                ok &= self.fit_steady(u, &mut parts);
            }
            ok
        };
        let converged = eta_ok && k0_ok;
        Verdict {
            converged,
            reason: parts.join("; "),
        }
    }

    /// Whether the fitted K0(t) is steady: its form the same over the last
    /// windows and its value at the scene's end settled.
    fn fit_steady(&mut self, u: &KernelUpdate, parts: &mut Vec<String>) -> bool {
        let Some(fit) = u.rate_fits.get(u.rate_fit_chosen as usize) else {
            parts.push("K0(t): no rate fit yet".into());
            self.chosen.clear();
            self.k0_at_end = None;
            return false;
        };
        self.chosen.push(fit.rate.kind);
        if self.chosen.len() > STEADY_WINDOWS {
            self.chosen.remove(0);
        }
        let same_form =
            self.chosen.len() == STEADY_WINDOWS && self.chosen.iter().all(|&k| k == fit.rate.kind);
        let at_end = u.k0.at(self.end_s);
        let moved = match self.k0_at_end {
            Some(before) if at_end.abs() > 0.0 => ((at_end - before) / at_end).abs(),
            _ => f64::INFINITY,
        };
        self.k0_at_end = Some(at_end);
        parts.push(format!(
            "K0(t) {:?}{}, at the end {at_end:.4e} (moved {} since the window before)",
            fit.rate.kind,
            if same_form {
                format!(" over the last {STEADY_WINDOWS} windows")
            } else {
                " (its form changed lately)".into()
            },
            percent(moved)
        ));
        same_form && moved <= self.within
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use schemas::messages::{Interval, K0Model};

    /// A kernel update with these estimates (also the burst test's).
    pub(crate) fn update(
        window: u32,
        eta: f64,
        eta_half: f64,
        k0: f64,
        k0_half: f64,
        aggs: u64,
    ) -> KernelUpdate {
        KernelUpdate {
            window,
            t0_s: window as f64,
            t1_s: window as f64 + 1.0,
            eta_per_s: eta,
            eta_ci95: Interval { lo: eta, hi: eta },
            eta_batch_ci95: Interval {
                lo: eta - eta_half,
                hi: eta + eta_half,
            },
            eta_ls_per_s: eta,
            eta_ls_rel_err: 0.0,
            collisions: 1000,
            k0: K0Model::constant(k0),
            k0_ci95: Interval {
                lo: k0 - k0_half,
                hi: k0 + k0_half,
            },
            aggregations: aggs,
            bed_volume_m3: 1.0,
            eta_sliding_per_s: eta,
            eta_sliding_ci95: Interval { lo: eta, hi: eta },
            eta_sliding_ls_per_s: eta,
            eta_sliding_ls_rel_err: 0.0,
            k0_window: k0,
            k0_window_ci95: Interval { lo: k0, hi: k0 },
            k0_feed: K0Feed::Cumulative,
            rate_fits: vec![],
            rate_fit_chosen: 0,
            surface: vec![],
            extrapolated: false,
            k0_size_exponent: 0.0,
            collision_exponent: schemas::messages::SHEAR_POWER,
            collision_scale_per_s: 0.0,
            pair_efficiency: Vec::new(),
        }
    }

    /// η alone (no aggregation in the scene): not before three windows,
    /// then as soon as its interval is narrow enough, and not while it is
    /// wider.
    #[test]
    fn eta_converges_once_its_interval_is_narrow_and_three_windows_are_in() {
        let mut c = Convergence::new(0.1, 100.0, 10.0);
        assert!(!c.judge(&update(0, 2.0, 0.01, 0.0, 0.0, 0)).converged);
        assert!(!c.judge(&update(1, 2.0, 0.01, 0.0, 0.0, 0)).converged);
        let v = c.judge(&update(2, 2.0, 0.21, 0.0, 0.0, 0));
        assert!(!v.converged && v.reason.contains("±10.5 %"), "{}", v.reason);
        let v = c.judge(&update(3, 2.0, 0.19, 0.0, 0.0, 0));
        assert!(v.converged, "{}", v.reason);
    }

    /// A scene that aggregates: η alone is not enough; K0 needs four
    /// windows with aggregation, an aggregation, and its interval.
    #[test]
    fn k0_is_judged_once_aggregation_has_run_four_windows() {
        let mut c = Convergence::new(0.1, 2.0, 30.0);
        for w in 0..2 {
            assert!(!c.judge(&update(w, 2.0, 0.01, 0.0, 0.0, 0)).converged);
        }
        // windows 2..5 aggregate: the fourth is judged on its interval
        for w in 2..5 {
            let v = c.judge(&update(w, 2.0, 0.01, 1e-3, 1e-5, 50));
            assert!(!v.converged && v.reason.contains("windows with aggregation"));
        }
        let v = c.judge(&update(5, 2.0, 0.01, 1e-3, 2e-4, 50));
        assert!(!v.converged && v.reason.contains("±20.0 %"), "{}", v.reason);
        let v = c.judge(&update(6, 2.0, 0.01, 1e-3, 5e-5, 80));
        assert!(v.converged, "{}", v.reason);
        // no aggregation at all: never
        let mut c = Convergence::new(0.1, 0.0, 30.0);
        for w in 0..8 {
            assert!(!c.judge(&update(w, 2.0, 0.01, 0.0, 0.0, 0)).converged);
        }
    }

    /// The fitted feed: the form must hold three windows and the value at
    /// the end settle.
    #[test]
    fn a_fitted_k0_must_keep_its_form_and_its_end_value() {
        use schemas::messages::RateFitRecord;
        let mut c = Convergence::new(0.1, 0.0, 30.0);
        let fitted = |w: u32, kind: K0Kind, c1: f64| {
            let mut u = update(w, 2.0, 0.01, 1e-3, 1e-5, 500);
            u.k0_feed = K0Feed::Fitted;
            u.k0 = K0Model {
                kind,
                coefficients: [1e-3, c1, 0.0],
            };
            u.rate_fits = vec![RateFitRecord {
                rate: u.k0,
                rel_err: 0.1,
            }];
            u
        };
        let mut verdicts = Vec::new();
        for (w, kind, c1) in [
            (0, K0Kind::Linear, 1e-5),
            (1, K0Kind::Linear, 1e-5),
            (2, K0Kind::Linear, 1e-5),
            (3, K0Kind::Exponential, -1e-2),
            (4, K0Kind::Exponential, -1e-2),
            (5, K0Kind::Exponential, -2e-2),
            (6, K0Kind::Exponential, -2e-2),
        ] {
            verdicts.push(c.judge(&fitted(w, kind, c1)).converged);
        }
        // 0–2 too few aggregation windows; 3 form new; 4 only two windows of
        // it; 5 three windows but the end value moved
        // (e^-0.3 → e^-0.6: 35 %); 6 steady
        assert_eq!(
            verdicts,
            [false, false, false, false, false, false, true],
            "{verdicts:?}"
        );
    }
}
