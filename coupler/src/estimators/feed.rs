//! What the coupler feeds the macro solver for each window.
//!
//! For window k the kernel update carries:
//! * η fitted on all windows up to and including k (Poisson ML and the
//!   study's least squares, cumulative from the statistics start), and the ML
//!   η over a sliding window (the last `eta_sliding_s` seconds);
//! * the efficiency K0, as the scene's `coupler.k0_feed` chooses
//!   (a documented choice): `cumulative` (default: aggregations over the
//!   collisions the fitted kernel predicts since aggregation started,
//!   constant over the window), `latest` (this window's alone), or `fitted`
//!   (the chosen fit of the aggregation rate [T6.2] over the window's
//!   predicted collision rate, so K0(t) keeps the fit's form; until four
//!   windows with aggregation exist it falls back to `cumulative`);
//! * K0 = 0 before aggregation starts, whatever the choice.
//!
//! η fed to the solver is the cumulative ML estimate.

use schemas::messages::{
    Interval, K0Feed, K0Kind, K0Model, KernelUpdate, PairFactor, PairRate, RateFitChoice,
    RateFitRecord, StatsWindow,
};

use crate::stats::intervals::poisson_mean;

use crate::estimators::efficiency::{Efficiency, fit_efficiency};
use crate::estimators::eta_fit::{EtaFit, fit_eta, shear_kernel_m3};
use crate::estimators::rate_fit::{Choice, choose, fit_all};
use crate::estimators::size_efficiency::{MergedVolume, SizeLaw, fit_size_law};
use crate::estimators::tally::Tally;
use schemas::scene::K0Size;

/// Windows with aggregation on that the rate fits [T6.2] need (the
/// quadratic has three parameters; one more leaves a residual).
pub const RATE_FIT_MIN_WINDOWS: usize = 4;

/// The online estimator: feed it windows in order.
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone)]
pub struct Feeder {
    v0_m3: f64,
    aggregation_from_s: f64,
    k0_feed: K0Feed,
    eta_sliding_s: f64,
    rate_fit_choice: Choice,
    k0_size: K0Size,
    tally: Tally,
    windows: Vec<WindowTally>,
}

#[derive(serde::Serialize, serde::Deserialize, Debug, Clone)]
struct WindowTally {
    t0_s: f64,
    t1_s: f64,
    active: bool,
    tally: Tally,
    /// Σ_ij K_ij E_ij / V: the window's expected collisions per unit η (s).
    per_eta_s: f64,
}

/// The estimates after a window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimates {
    pub eta: EtaFit,
    pub eta_sliding: EtaFit,
    pub efficiency: Efficiency,
    pub window_efficiency: Efficiency,
}

impl Feeder {
    pub fn new(v0_m3: f64, aggregation_from_s: f64) -> Self {
        Self::with_options(
            v0_m3,
            aggregation_from_s,
            K0Feed::Cumulative,
            5.0,
            RateFitChoice::Aicc,
        )
    }

    pub fn with_options(
        v0_m3: f64,
        aggregation_from_s: f64,
        k0_feed: K0Feed,
        eta_sliding_s: f64,
        rate_fit_choice: RateFitChoice,
    ) -> Self {
        Feeder {
            v0_m3,
            aggregation_from_s,
            k0_feed,
            eta_sliding_s,
            rate_fit_choice: match rate_fit_choice {
                RateFitChoice::Aicc => Choice::Aicc,
                RateFitChoice::SmallestError => Choice::SmallestError,
            },
            k0_size: K0Size::Constant,
            tally: Tally::default(),
            windows: Vec::new(),
        }
    }

    /// The fits and the feed, as `scene`'s `[coupler]` asks.
    pub fn for_scene(scene: &schemas::scene::Scene) -> Self {
        Feeder::with_options(
            scene.v0_m3(),
            scene.time.aggregation_from_s,
            scene.coupler.k0_feed,
            scene.coupler.eta_sliding_s,
            scene.coupler.rate_fit_choice,
        )
        .with_k0_size(scene.coupler.k0_size)
    }

    pub fn tally(&self) -> &Tally {
        &self.tally
    }

    /// Each window's collisions N_k and expected collisions per unit η
    /// E_k (s), in order: what the batch means and the burst test read.
    pub fn window_exposures(&self) -> Vec<(u64, f64)> {
        self.windows
            .iter()
            .map(|wt| (wt.tally.collisions, wt.per_eta_s))
            .collect()
    }

    /// Collisions per second the kernel `eta` predicts over a window's tally.
    /// Whether the fed efficiency depends on the merged volume (the
    /// scene's `coupler.k0_size`; one K0 for every pair unless set).
    pub fn with_k0_size(mut self, k0_size: K0Size) -> Self {
        self.k0_size = k0_size;
        self
    }

    /// The efficiency's size law over the merges since aggregation began:
    /// α from each merged volume's merges per collision counted (the DPM's
    /// own law, as `coupler report` fits it; against the collisions the
    /// kernel predicts, α would also take up the shear shape's misfit and
    /// any error of the exposure estimate), then E1 such that the fed
    /// kernel expects the merges counted
    /// (as K0 is defined: α = 0 gives the cumulative K0). Returns the law
    /// fed and the law of the counted collisions (its E1 in merges per
    /// collision counted, what the pairs' own efficiencies are held
    /// against); `None` until merges at two merged volumes determine α.
    fn size_law(&self, eta: &EtaFit) -> Option<(SizeLaw, SizeLaw)> {
        let mut by_volume = std::collections::BTreeMap::<u32, (f64, f64, u64)>::new();
        for (&(i, j), p) in &self.tally.pairs {
            let e = by_volume.entry(i + j).or_default();
            e.0 += p.active_collisions as f64;
            e.1 += eta.ml_per_s * shear_kernel_m3(i, j, self.v0_m3) * p.active_exposure_per_volume;
            e.2 += p.aggregations;
        }
        let counted = |pick: fn(&(f64, f64, u64)) -> f64| -> Vec<MergedVolume> {
            by_volume
                .iter()
                .map(|(&v, e)| MergedVolume {
                    v_in_v0: v as f64,
                    collisions: pick(e),
                    merges: e.2,
                })
                .collect()
        };
        let law = fit_size_law(&counted(|e| e.0))?;
        let predicted = counted(|e| e.1);
        let per_e1: f64 = predicted
            .iter()
            .map(|m| m.collisions * m.v_in_v0.powf(-law.alpha))
            .sum();
        (per_e1 > 0.0).then(|| {
            (
                SizeLaw {
                    e1: law.merges as f64 / per_e1,
                    ..law
                },
                law,
            )
        })
    }

    /// `update` with the size law fed (K0 then the efficiency at V0),
    /// and with `per_pair` each class pair's pooled efficiency over the
    /// law ([`crate::estimators::efficiency_models`]; the law for the
    /// pairs the bed has not made), E1 then such that the fed kernel
    /// expects the merges counted. `None` before aggregation starts or
    /// until the merges so far determine a law.
    fn with_size_law(
        &self,
        update: &KernelUpdate,
        eta: &EtaFit,
        per_pair: bool,
    ) -> Option<KernelUpdate> {
        if update.t0_s < self.aggregation_from_s {
            return None;
        }
        let (fed, counted) = self.size_law(eta)?;
        let mut update = update.clone();
        update.k0 = K0Model::constant(fed.e1);
        update.k0_size_exponent = fed.alpha;
        if !per_pair {
            return Some(update);
        }
        use crate::estimators::efficiency_models::{fit_kappa, pair_efficiencies};
        let (kappa, _, _) = fit_kappa(&self.tally, counted.e1, counted.alpha);
        let factors: std::collections::BTreeMap<(u32, u32), f64> =
            pair_efficiencies(&self.tally, counted.e1, counted.alpha, kappa)
                .iter()
                .map(|p| ((p.i, p.j), p.pooled / p.law))
                .collect();
        // E1 such that the fed kernel, law times factors, expects the merges
        let per_e1: f64 = self
            .tally
            .pairs
            .iter()
            .map(|(ij, p)| {
                eta.ml_per_s
                    * shear_kernel_m3(ij.0, ij.1, self.v0_m3)
                    * p.active_exposure_per_volume
                    * f64::from(ij.0 + ij.1).powf(-fed.alpha)
                    * factors.get(ij).copied().unwrap_or(1.0)
            })
            .sum();
        if per_e1 > 0.0 {
            update.k0 = K0Model::constant(fed.merges as f64 / per_e1);
            update.pair_efficiency = factors
                .into_iter()
                .map(|((i, j), factor)| PairFactor { i, j, factor })
                .collect();
        }
        Some(update)
    }

    /// `update` (this window's, from [`Feeder::window`], one K0 for every
    /// pair) with the efficiency the merges so far support best by AICc
    /// (`coupler.k0_size = "auto"`): one K0, the size law, or the size law
    /// times each pair's pooled efficiency, fed as `"constant"`,
    /// `"power-law"` and `"per-pair"` feed them. The second value says
    /// which was fed and why, with every candidate's AICc.
    pub fn with_auto_efficiency(
        &self,
        update: KernelUpdate,
        eta: &EtaFit,
    ) -> (KernelUpdate, String) {
        use crate::estimators::efficiency_models::{EfficiencyModel, compare};
        if update.t0_s < self.aggregation_from_s {
            return (update, "constant: aggregation is not on yet".to_owned());
        }
        let fits = compare(&self.tally);
        let scores = aicc_scores(fits.iter().map(|f| (f.model.name(), f.aicc)));
        let Some(best) = fits.first().filter(|f| f.aicc.is_finite()) else {
            return (
                update,
                "constant: too few merges to compare the efficiencies".to_owned(),
            );
        };
        let per_pair = match best.model {
            EfficiencyModel::Constant => {
                return (update, format!("constant: the lowest AICc ({scores})"));
            }
            EfficiencyModel::MergedSize => false,
            _ => true,
        };
        let Some(fed) = self.with_size_law(&update, eta, per_pair) else {
            return (
                update,
                format!("constant: the size law is not determined yet ({scores})"),
            );
        };
        let alpha = fed.k0_size_exponent;
        let what = match best.kappa {
            Some((k, _)) if best.model == EfficiencyModel::Pooled => format!(
                "per-pair (pooled toward the size law, κ = {k:.3e} collisions; α = {alpha:.3})"
            ),
            _ => format!("power-law (α = {alpha:.3})"),
        };
        (fed, format!("{what}: the lowest AICc ({scores})"))
    }

    fn predicted_rate(&self, w: &WindowTally, eta: f64) -> f64 {
        eta * w.per_eta_s / (w.t1_s - w.t0_s)
    }

    /// K'_ij with its exact Poisson interval per pair, and ηK_ij.
    fn surface(&self, eta: f64) -> Vec<PairRate> {
        self.tally
            .pairs
            .iter()
            .filter(|(_, p)| p.exposure_per_volume > 0.0)
            .map(|(&(i, j), p)| {
                let e = p.exposure_per_volume;
                let ci = poisson_mean(p.collisions, 0.05);
                PairRate {
                    i,
                    j,
                    collisions: p.collisions,
                    measured_m3_per_s: p.collisions as f64 / e,
                    measured_ci95: Interval {
                        lo: ci.lo / e,
                        hi: ci.hi / e,
                    },
                    fitted_m3_per_s: eta * shear_kernel_m3(i, j, self.v0_m3),
                }
            })
            .collect()
    }

    /// `update` (this window's, from [`Feeder::window`]) with the power
    /// collision kernel a (i^⅓ + j^⅓)^b fitted to everything tallied in
    /// place of the shear kernel (`coupler.collision_kernel = "power"`),
    /// and K0 the merges over the collisions that kernel predicts (a pure
    /// function of the tally, so a resumed or replayed run feeds the same;
    /// the scene check keeps it to the cumulative, size-independent K0).
    pub fn with_power_kernel(&self, update: KernelUpdate) -> KernelUpdate {
        use crate::estimators::collision_models::{CollisionModel, fit};
        match fit(CollisionModel::Power, &self.tally, self.v0_m3) {
            Some(f) => self.fed_power(update, &f),
            None => update,
        }
    }

    /// `update` with the collision kernel the counts so far support best
    /// of the two the macro solver takes (`coupler.collision_kernel =
    /// "auto"`): the power law a (i^⅓ + j^⅓)^b as
    /// [`Self::with_power_kernel`] feeds it where its AICc is below the
    /// shear kernel's, else the shear kernel as `update` has it (also
    /// while the power law has too few pairs for a finite AICc). The
    /// second value says which was fed and why, with every candidate's
    /// AICc (kinetic theory's shape too, which the solver does not take).
    pub fn with_auto_kernel(&self, update: KernelUpdate) -> (KernelUpdate, String) {
        use crate::estimators::collision_models::{CollisionModel, compare};
        let fits = compare(&self.tally, self.v0_m3);
        let of = |m| fits.iter().find(|f| f.model == m);
        let (Some(shear), Some(power)) = (of(CollisionModel::Shear), of(CollisionModel::Power))
        else {
            return (update, "shear: no collisions counted yet".to_owned());
        };
        let scores = aicc_scores(fits.iter().map(|f| (f.model.name(), f.aicc)));
        let unfed = match fits.first() {
            Some(f) if f.model == CollisionModel::Kinetic => {
                "; kinetic theory's shape fits best, but the macro solver takes the power family only"
            }
            _ => "",
        };
        if !power.aicc.is_finite() {
            let why = format!(
                "shear: {} class pairs are too few for the power law's two parameters",
                power.pairs
            );
            return (update, why);
        }
        if power.aicc < shear.aicc {
            let b = power.parameters[1];
            let why = format!(
                "power, b = {:.3} [{:.3}, {:.3}]: the lower AICc ({scores}){unfed}",
                b.value, b.ci95.lo, b.ci95.hi
            );
            (self.fed_power(update, power), why)
        } else {
            (update, format!("shear: the lower AICc ({scores}){unfed}"))
        }
    }

    /// `update` with the fitted power kernel `f` fed in the shear kernel's
    /// place, K0 the merges over the collisions it predicts.
    fn fed_power(
        &self,
        mut update: KernelUpdate,
        f: &crate::estimators::collision_models::ModelFit,
    ) -> KernelUpdate {
        use crate::estimators::collision_models::power_kernel;
        let (a, b) = (f.parameters[0].value, f.parameters[1].value);
        if update.k0 != K0Model::ZERO {
            let e = crate::estimators::efficiency::fit_efficiency_with(
                &self.tally,
                power_kernel(a, b, self.v0_m3),
            );
            update.k0 = K0Model::constant(e.k0);
            update.k0_ci95 = e.ci95;
        }
        update.collision_exponent = b;
        update.collision_scale_per_s = a;
        update
    }

    /// The kernel update for window `w` as the scene's `[coupler]` asks
    /// it: [`Feeder::window`], then the collision kernel and, under
    /// `k0_size = "auto"`, the efficiency it names; with the lines the
    /// `auto` choices log ("window k (t = … s): collision kernel …",
    /// "… efficiency …"). What `coupler live` feeds, and `coupler refeed`
    /// in hindsight.
    pub fn feed(
        &mut self,
        w: &StatsWindow,
        spec: &schemas::scene::CouplerSpec,
    ) -> (KernelUpdate, Estimates, Vec<String>) {
        use schemas::scene::CollisionKernel;
        let (update, estimates) = self.window(w);
        let eta = estimates.eta;
        let mut lines = Vec::new();
        let update = match spec.collision_kernel {
            CollisionKernel::Shear => update,
            CollisionKernel::Power => self.with_power_kernel(update),
            CollisionKernel::Auto => {
                let (update, why) = self.with_auto_kernel(update);
                lines.push(format!(
                    "window {} (t = {} s): collision kernel {why}",
                    update.window, update.t1_s
                ));
                update
            }
        };
        let update = if spec.k0_size == K0Size::Auto {
            let (update, why) = self.with_auto_efficiency(update, &eta);
            lines.push(format!(
                "window {} (t = {} s): efficiency {why}",
                update.window, update.t1_s
            ));
            update
        } else {
            update
        };
        (update, estimates, lines)
    }

    /// Takes window `w` and returns the kernel update for its interval.
    pub fn window(&mut self, w: &StatsWindow) -> (KernelUpdate, Estimates) {
        let on = w.t0_s >= self.aggregation_from_s;
        let mut this = Tally::default();
        this.add(w, on);
        self.tally.merge(&this);
        let per_eta_s = this
            .pairs
            .iter()
            .map(|(&(i, j), p)| shear_kernel_m3(i, j, self.v0_m3) * p.exposure_per_volume)
            .sum();
        self.windows.push(WindowTally {
            t0_s: w.t0_s,
            t1_s: w.t1_s,
            active: on,
            tally: this,
            per_eta_s,
        });
        let eta = fit_eta(&self.tally, self.v0_m3);
        // each window's collisions and expected collisions per unit η
        let per_window = self.window_exposures();
        // the sliding η: the windows that began within the last
        // `eta_sliding_s`, this one at least
        let mut sliding = Tally::default();
        for (_, wt) in self
            .windows
            .iter()
            .rev()
            .enumerate()
            .take_while(|(i, wt)| *i == 0 || wt.t0_s >= w.t1_s - self.eta_sliding_s - 1e-9)
        {
            sliding.merge(&wt.tally);
        }
        let eta_sliding = fit_eta(&sliding, self.v0_m3);
        let efficiency = fit_efficiency(&self.tally, &eta, self.v0_m3);
        let current = self.windows.last().expect("just pushed");
        let window_efficiency = fit_efficiency(&current.tally, &eta, self.v0_m3);

        // the rate fits over the windows with aggregation on
        let active: Vec<&WindowTally> = self.windows.iter().filter(|wt| wt.active).collect();
        let t: Vec<f64> = active.iter().map(|wt| 0.5 * (wt.t0_s + wt.t1_s)).collect();
        let y: Vec<f64> = active
            .iter()
            .map(|wt| wt.tally.aggregations as f64 / (wt.t1_s - wt.t0_s))
            .collect();
        let fits = if active.len() >= RATE_FIT_MIN_WINDOWS {
            fit_all(&t, &y)
        } else {
            Vec::new()
        };
        let chosen = choose(&fits, t.len(), self.rate_fit_choice);
        let chosen_index = chosen
            .and_then(|c| fits.iter().position(|f| f.model == c.model))
            .unwrap_or(0) as u32;

        let k0 = if !on {
            K0Model::ZERO
        } else {
            match (self.k0_feed, chosen) {
                (K0Feed::Latest, _) => K0Model::constant(window_efficiency.k0),
                (K0Feed::Fitted, Some(fit)) => {
                    let c = self.predicted_rate(current, eta.ml_per_s);
                    scale_model(fit.model, if c > 0.0 { 1.0 / c } else { 0.0 })
                }
                _ => K0Model::constant(efficiency.k0),
            }
        };
        let update = KernelUpdate {
            window: w.window,
            t0_s: w.t0_s,
            t1_s: w.t1_s,
            eta_per_s: eta.ml_per_s,
            eta_ci95: eta.ml_ci95,
            eta_batch_ci95: crate::estimators::batch_means::eta_batch_ci95(&per_window)
                .unwrap_or(eta.ml_ci95),
            eta_ls_per_s: eta.ls_per_s,
            eta_ls_rel_err: eta.ls_rel_err,
            collisions: eta.collisions,
            k0,
            k0_ci95: efficiency.ci95,
            aggregations: efficiency.aggregations,
            bed_volume_m3: w.bed_volume_m3,
            eta_sliding_per_s: eta_sliding.ml_per_s,
            eta_sliding_ci95: eta_sliding.ml_ci95,
            eta_sliding_ls_per_s: eta_sliding.ls_per_s,
            eta_sliding_ls_rel_err: eta_sliding.ls_rel_err,
            k0_window: window_efficiency.k0,
            k0_window_ci95: window_efficiency.ci95,
            k0_feed: self.k0_feed,
            rate_fits: fits
                .iter()
                .map(|f| RateFitRecord {
                    rate: f.model,
                    rel_err: f.rel_err,
                })
                .collect(),
            rate_fit_chosen: chosen_index,
            surface: self.surface(eta.ml_per_s),
            extrapolated: false,
            k0_size_exponent: 0.0,
            collision_exponent: schemas::messages::SHEAR_POWER,
            collision_scale_per_s: 0.0,
            pair_efficiency: Vec::new(),
        };
        // the size law (and each pair's efficiency over it), when the
        // scene asks for it and the merges so far determine one
        let update = match self.k0_size {
            K0Size::Constant | K0Size::Auto => update,
            K0Size::PowerLaw => self.with_size_law(&update, &eta, false).unwrap_or(update),
            K0Size::PerPair => self.with_size_law(&update, &eta, true).unwrap_or(update),
        };
        (
            update,
            Estimates {
                eta,
                eta_sliding,
                efficiency,
                window_efficiency,
            },
        )
    }
}

/// "name AICc, …" of the candidates with a finite AICc, in their order:
/// what an `auto` choice's log line lists.
fn aicc_scores<'a>(fits: impl Iterator<Item = (&'a str, f64)>) -> String {
    fits.filter(|(_, a)| a.is_finite())
        .map(|(name, a)| format!("{name} {a:.1}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The model times a constant.
fn scale_model(m: K0Model, f: f64) -> K0Model {
    let [c0, c1, c2] = m.coefficients;
    let coefficients = match m.kind {
        K0Kind::Exponential => [c0 * f, c1, 0.0],
        _ => [c0 * f, c1 * f, c2 * f],
    };
    K0Model {
        kind: m.kind,
        coefficients,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimators::collision_models::power_kernel;
    use crate::synthetic::{Scale, window_with};

    const V0: f64 = 1e-9;

    /// `windows` windows whose collisions follow a (i^⅓ + j^⅓)^b, through a
    /// feeder: the feeder and its last update.
    fn fed(b: f64, windows: u32) -> (Feeder, KernelUpdate) {
        let scale = Scale {
            classes: 8,
            collisions: 400_000,
            aggregations: 300,
        };
        let mut f = Feeder::new(V0, 0.0);
        let mut last = None;
        for k in 0..windows {
            let w = window_with(k, scale, 1e-3, power_kernel(1.0, b, V0));
            last = Some(f.window(&w).0);
        }
        (f, last.expect("a window"))
    }

    /// Four such windows: the last update and the auto kernel's choice on it.
    fn auto_after(b: f64) -> (KernelUpdate, KernelUpdate, String) {
        let (f, update) = fed(b, 4);
        let (fed, why) = f.with_auto_kernel(update.clone());
        (update, fed, why)
    }

    /// Counts of the shear shape (b = 3, exact up to rounding): the power
    /// law gains no likelihood for its second parameter, and `auto` feeds
    /// the shear kernel untouched; counts of b = 2: it feeds the power law
    /// with b within its interval of 2, and K0 against that kernel. Each
    /// says why, with the AICc of every candidate.
    #[test]
    fn auto_feeds_the_kernel_the_counts_came_from() {
        let (update, fed, why) = auto_after(3.0);
        assert_eq!(fed, update, "{why}");
        assert!(why.starts_with("shear: the lower AICc ("), "{why}");
        assert!(
            ["shear ", "power ", "kinetic "]
                .iter()
                .all(|m| why.contains(m)),
            "{why}"
        );

        let (update, fed, why) = auto_after(2.0);
        assert!(why.starts_with("power, b = "), "{why}");
        assert!(
            (fed.collision_exponent - 2.0).abs() < 0.01,
            "{}",
            fed.collision_exponent
        );
        assert!(fed.collision_scale_per_s > 0.0);
        assert_ne!(
            fed.k0, update.k0,
            "K0 against the power kernel's collisions"
        );
        assert_eq!(
            (fed.eta_per_s, fed.window),
            (update.eta_per_s, update.window),
            "the rest of the update as it was"
        );
    }

    /// `auto` on a power choice feeds what `collision_kernel = "power"`
    /// feeds; with nothing counted it feeds the update as it is.
    #[test]
    fn auto_feeds_as_the_named_kernels_do() {
        let (f, update) = fed(2.4, 3);
        let (auto, _) = f.with_auto_kernel(update.clone());
        assert_eq!(auto, f.with_power_kernel(update.clone()));

        let (fed, why) = Feeder::new(V0, 0.0).with_auto_kernel(update.clone());
        assert_eq!(fed, update);
        assert!(why.contains("no collisions counted yet"), "{why}");
    }

    /// Shear-kernel windows whose merges per pair are drawn from the
    /// efficiency `e(i, j)` (binomial on each pair's collisions; the class
    /// numbers held, as merges are few), through a feeder of `size`.
    fn merged_by(
        e: impl Fn(u32, u32) -> f64,
        size: K0Size,
        windows: u32,
    ) -> (Feeder, KernelUpdate) {
        use rand::SeedableRng;
        use rand_distr::{Binomial, Distribution};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        let scale = Scale {
            classes: 8,
            collisions: 2_000_000,
            aggregations: 0,
        };
        let mut f = Feeder::new(V0, 0.0).with_k0_size(size);
        let mut last = None;
        for k in 0..windows {
            let mut w = crate::synthetic::window(k, scale, V0, 1e-3);
            for p in &mut w.pairs {
                p.aggregations = Binomial::new(p.collisions, e(p.i, p.j))
                    .unwrap()
                    .sample(&mut rng);
            }
            last = Some(f.window(&w).0);
        }
        (f, last.expect("a window"))
    }

    fn law(i: u32, j: u32) -> f64 {
        2e-3 * f64::from(i + j).powf(-1.5)
    }

    /// The law with 1–1 three times and 1–2 half its efficiency.
    fn off_law(i: u32, j: u32) -> f64 {
        law(i, j)
            * match (i, j) {
                (1, 1) => 3.0,
                (1, 2) => 0.5,
                _ => 1.0,
            }
    }

    /// `per-pair` feeds the size law times each pair's pooled efficiency
    /// over it: the pairs off the law carry factors on their side of 1,
    /// and the fed kernel (η K_ij, the law, the factors) expects exactly
    /// the merges counted, as K0 is defined.
    #[test]
    fn per_pair_feeds_each_pairs_efficiency_over_the_law() {
        let (f, u) = merged_by(off_law, K0Size::PerPair, 4);
        let factor = |i, j| {
            u.pair_efficiency
                .iter()
                .find(|p| (p.i, p.j) == (i, j))
                .map(|p| p.factor)
                .unwrap_or_else(|| panic!("pair {i}–{j} not fed: {:?}", u.pair_efficiency))
        };
        // against the law fitted to all pairs (which the two pull toward
        // themselves): 1–1 above it, 1–2 below, their ratio over the
        // law's at least half the truth's six
        let (f11, f12) = (factor(1, 1), factor(1, 2));
        assert!(
            f11 > 1.0 && f12 < 1.0 && f11 / f12 > 3.0,
            "{:?}",
            u.pair_efficiency
        );
        assert!(u.k0_size_exponent > 0.5, "α = {}", u.k0_size_exponent);
        let t = f.tally();
        let expected: f64 = t
            .pairs
            .iter()
            .map(|(&(i, j), p)| {
                let fij = u
                    .pair_efficiency
                    .iter()
                    .find(|q| (q.i, q.j) == (i, j))
                    .map_or(1.0, |q| q.factor);
                u.k0.at(u.t1_s)
                    * u.eta_per_s
                    * shear_kernel_m3(i, j, V0)
                    * p.active_exposure_per_volume
                    * f64::from(i + j).powf(-u.k0_size_exponent)
                    * fij
            })
            .sum();
        let merges = t.aggregations as f64;
        assert!(
            (expected / merges - 1.0).abs() < 1e-9,
            "{expected} against {merges}"
        );
        // the size law alone: no factors, and the same α
        let (_, plain) = merged_by(off_law, K0Size::PowerLaw, 4);
        assert!(plain.pair_efficiency.is_empty());
        assert_eq!(plain.k0_size_exponent, u.k0_size_exponent);
    }

    /// `auto` picks the pooled per-pair efficiency where pairs leave the
    /// law, and feeds exactly what `per-pair` feeds; on the law's own
    /// merges it feeds what its reason names, as that feed would; before
    /// any merge it feeds one K0 and says why.
    #[test]
    fn auto_efficiency_feeds_as_the_named_feeds_do() {
        let (f, u) = merged_by(off_law, K0Size::Auto, 4);
        assert!(u.pair_efficiency.is_empty() && u.k0_size_exponent == 0.0);
        let (fed, why) = f.with_auto_efficiency(u, &fit_eta(f.tally(), V0));
        assert!(
            why.starts_with("per-pair (pooled toward the size law, κ = "),
            "{why}"
        );
        assert!(
            why.contains("constant ") && why.contains("merged-size "),
            "{why}"
        );
        assert_eq!(fed, merged_by(off_law, K0Size::PerPair, 4).1, "{why}");

        let (f, u) = merged_by(law, K0Size::Auto, 4);
        let (fed, why) = f.with_auto_efficiency(u.clone(), &fit_eta(f.tally(), V0));
        let named = if why.starts_with("per-pair") {
            K0Size::PerPair
        } else if why.starts_with("power-law") {
            K0Size::PowerLaw
        } else {
            assert!(why.starts_with("constant"), "{why}");
            K0Size::Constant
        };
        assert_ne!(named, K0Size::Constant, "the law's α = 1.5 is plain: {why}");
        assert_eq!(fed, merged_by(law, named, 4).1, "{why}");

        let (f, u) = merged_by(|_, _| 0.0, K0Size::Auto, 2);
        let (fed, why) = f.with_auto_efficiency(u.clone(), &fit_eta(f.tally(), V0));
        assert_eq!(fed, u);
        assert!(why.starts_with("constant: "), "{why}");
    }
}
