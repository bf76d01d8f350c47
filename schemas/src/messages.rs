//! Every message exchanged between the processes, defined once.
//!
//! Rules that keep these types on both wires (postcard over iceoryx2, JSON in
//! MCAP) and readable by Foxglove:
//! * no `Option` (Foxglove's JSON-schema subset has no nullable unions);
//! * enums are unit-only (a string in JSON, a varint in postcard);
//! * no `#[serde(flatten)]`, `untagged` or `skip_serializing_if` (postcard is
//!   not self-describing);
//! * SI units, with the unit in the field name.
//!
//! Size classes are volume based [docs/model.md §2.4]: class `k` holds particles of
//! volume `k·V0`. Class data is sparse and unbounded (`Vec`), because
//! aggregation grows particles to hundreds of `V0`.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Number of particles in one size class.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct ClassCount {
    /// Class index k ≥ 1: particle volume k·V0.
    pub class: u32,
    /// Number of particles of the class in the bed.
    pub count: u64,
}

/// Geometry of the bed (or of the well-mixed box).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct BedGeometry {
    pub width_m: f64,
    pub depth_m: f64,
    pub height_m: f64,
}

/// Published once by micro-dpm before the first window: what this run is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RunDescription {
    pub run_id: String,
    pub scene_name: String,
    /// The micro model, e.g. `well-mixed`.
    pub model: String,
    pub seed: u64,
    /// Volume of the smallest particle (class 1), m³.
    pub v0_m3: f64,
    pub bed: BedGeometry,
    /// Class numbers at t = 0 (also at the first window's start, since
    /// aggregation cannot start before the statistics).
    pub initial: Vec<ClassCount>,
    pub statistics_from_s: f64,
    pub aggregation_from_s: f64,
    pub end_s: f64,
    pub window_s: f64,
    /// Number of statistics windows the micro side will publish.
    pub windows: u32,
}

/// Collisions and aggregation outcomes of one unordered class pair (i ≤ j).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct PairCount {
    pub i: u32,
    pub j: u32,
    /// Collisions between a class-i and a class-j particle (same-class pairs
    /// are counted once per collision).
    pub collisions: u64,
    /// Collisions that merged the two particles.
    pub aggregations: u64,
    /// Collisions drawn to merge that rebounded for lack of room [docs/model.md §2.5].
    pub refusals: u64,
}

/// One aggregation inside a window: at `t_s` a class-i and a class-j particle
/// became one class-(i+j) particle. With the window's starting class numbers
/// this gives N_k(t) exactly, and so the exposures ∫N_i N_j dt.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Merge {
    pub t_s: f64,
    pub i: u32,
    pub j: u32,
}

/// A statistics window of the micro side, sim-time interval [t0, t1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct StatsWindow {
    /// Window index, 0 for the first window after `statistics_from_s`.
    pub window: u32,
    pub t0_s: f64,
    pub t1_s: f64,
    /// Class numbers at t0 (classes with count > 0, ascending).
    pub counts_t0: Vec<ClassCount>,
    /// Aggregations in time order; exposures follow from these and `counts_t0`.
    pub merges: Vec<Merge>,
    /// Pairs with at least one collision, ascending (i, j).
    pub pairs: Vec<PairCount>,
    /// Class numbers at t1.
    pub counts_t1: Vec<ClassCount>,
    /// Bed volume used to turn numbers into concentrations [T4, remark 4.1], m³.
    pub bed_volume_m3: f64,
    /// Mean particle height averaged over the window's steps, m.
    pub mean_bed_height_m: f64,
    /// Gas pressure at the bottom minus the outlet's, averaged over the
    /// window's flow steps, Pa (0 for a scene without gas).
    pub pressure_drop_pa: f64,
    /// Events (collision candidates or flow steps) the micro model processed.
    pub events: u64,
    /// Wall time the micro side spent on this window, s.
    pub wall_s: f64,
    /// CPU time (all its threads) the micro side spent on this window, s:
    /// its cost on a shared machine, where wall time also counts what else
    /// runs. 0 in recordings made before it was recorded.
    #[serde(default)]
    pub cpu_s: f64,
}

impl StatsWindow {
    /// The window without its clock readings (`wall_s`, `cpu_s`): what two
    /// runs of one scene and seed must agree on bit for bit.
    pub fn without_clocks(&self) -> StatsWindow {
        StatsWindow {
            wall_s: 0.0,
            cpu_s: 0.0,
            ..self.clone()
        }
    }
}

/// Functional form of the aggregation efficiency K0(t) [T2.7, T6.2].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum K0Kind {
    /// K0 = c0
    Constant,
    /// K0 = c0 + c1 t
    Linear,
    /// K0 = c0 + c1 t + c2 t²
    Quadratic,
    /// K0 = c0 exp(c1 t)
    Exponential,
}

/// K0(t) as fed to the macro solver; `coefficients` are c0, c1, c2 (unused ones 0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct K0Model {
    pub kind: K0Kind,
    pub coefficients: [f64; 3],
}

/// As a formula in t (s): `1.011e-3`, `1.0e-3 + 2.0e-5 t`,
/// `1.0e-3 + 2.0e-5 t + 3.0e-7 t²`, `1.0e-3 exp(-2.0e-2 t)`.
impl std::fmt::Display for K0Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [c0, c1, c2] = self.coefficients;
        let term = |c: f64| {
            if c < 0.0 {
                format!(" − {:.3e}", -c)
            } else {
                format!(" + {c:.3e}")
            }
        };
        match self.kind {
            K0Kind::Constant => write!(f, "{c0:.4e}"),
            K0Kind::Linear => write!(f, "{c0:.4e}{} t", term(c1)),
            K0Kind::Quadratic => write!(f, "{c0:.4e}{} t{} t²", term(c1), term(c2)),
            K0Kind::Exponential => write!(f, "{c0:.4e} exp({c1:.3e} t)"),
        }
    }
}

impl K0Model {
    pub const ZERO: K0Model = K0Model::constant(0.0);

    pub const fn constant(value: f64) -> Self {
        K0Model {
            kind: K0Kind::Constant,
            coefficients: [value, 0.0, 0.0],
        }
    }

    /// K0 at sim time `t_s`.
    pub fn at(&self, t_s: f64) -> f64 {
        let [c0, c1, c2] = self.coefficients;
        match self.kind {
            K0Kind::Constant => c0,
            K0Kind::Linear => c0 + c1 * t_s,
            K0Kind::Quadratic => c0 + c1 * t_s + c2 * t_s * t_s,
            K0Kind::Exponential => c0 * (c1 * t_s).exp(),
        }
    }
}

/// A closed interval [lo, hi].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Interval {
    pub lo: f64,
    pub hi: f64,
}

impl Interval {
    pub fn contains(&self, x: f64) -> bool {
        self.lo <= x && x <= self.hi
    }
}

/// The coupler's kernel for the macro solver over [t0, t1):
/// β_ij(t) = K0(t) · η · V0 (i^⅓ + j^⅓)³ / V_bed  [T2.7, T4.4, docs/model.md §1 units].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct KernelUpdate {
    /// The statistics window this update answers.
    pub window: u32,
    pub t0_s: f64,
    pub t1_s: f64,
    /// Bed parameter η fed to the solver (Poisson maximum likelihood), 1/s.
    pub eta_per_s: f64,
    /// 95 % interval of η (exact Poisson bounds).
    pub eta_ci95: Interval,
    /// 95 % interval of `eta_per_s` from the window-to-window scatter
    /// (batch means): it holds when collisions are correlated, as in a
    /// fluidized bed, where the Poisson interval is too narrow. Equal to
    /// `eta_ci95` until three windows are in.
    pub eta_batch_ci95: Interval,
    /// The study's least-squares η [T5.6] and its relative error [T5.7].
    pub eta_ls_per_s: f64,
    pub eta_ls_rel_err: f64,
    /// Collisions behind the η estimate.
    pub collisions: u64,
    /// Aggregation efficiency fed to the solver.
    pub k0: K0Model,
    /// 95 % interval of the efficiency estimate (Clopper–Pearson).
    pub k0_ci95: Interval,
    /// Aggregations behind the K0 estimate.
    pub aggregations: u64,
    /// Bed volume the kernel is divided by, m³.
    pub bed_volume_m3: f64,
    /// Poisson ML η over the sliding window (the last `eta_sliding_s` of windows).
    pub eta_sliding_per_s: f64,
    pub eta_sliding_ci95: Interval,
    /// The study's least squares over the same sliding window.
    pub eta_sliding_ls_per_s: f64,
    pub eta_sliding_ls_rel_err: f64,
    /// This window's own efficiency and its interval.
    pub k0_window: f64,
    pub k0_window_ci95: Interval,
    /// What `k0` is: the cumulative efficiency, this window's, or the
    /// rate fit divided by the predicted collision rate.
    pub k0_feed: K0Feed,
    /// The study's fits of aggregations per second over time [T6.2] (empty
    /// until there are enough windows), and the chosen one's index (by the
    /// scene's `coupler.rate_fit_choice`).
    pub rate_fits: Vec<RateFitRecord>,
    pub rate_fit_chosen: u32,
    /// The measured collision surface per class pair (pairs with exposure).
    pub surface: Vec<PairRate>,
    /// The micro side had stopped (`coupler.micro_policy`): this update is
    /// the last measured one carried on to a later window, η as it was and
    /// K0(t) extrapolated; `window`, `t0_s` and `t1_s` are the later
    /// window's.
    #[serde(default)]
    pub extrapolated: bool,
    /// The efficiency's fall with the merged volume, α: the macro solver
    /// multiplies β_ij by (i + j)^−α (the merged volume in V0), so that
    /// `k0` is the efficiency at V0. 0 (the study's factorisation, and
    /// every recording made before it existed): one efficiency for every
    /// pair. Fed when the scene's `coupler.k0_size` is `power-law`.
    #[serde(default)]
    pub k0_size_exponent: f64,
    /// The collision kernel's power b: the macro solver takes β_ij ∝
    /// (i^⅓ + j^⅓)^b with [`KernelUpdate::collision_scale_per_s`] in η's
    /// place (`coupler.collision_kernel = "power"`, b fitted each window).
    /// 3, the shear kernel: the study's, and every recording made before
    /// it existed.
    #[serde(default = "shear_power")]
    pub collision_exponent: f64,
    /// The power kernel's scale a, 1/s: β_ij = K0 a V0 (i^⅓ + j^⅓)^b /
    /// V_bed. 0 (the shear kernel, and every recording before it): the
    /// solver takes `eta_per_s` (a nullable field is outside the JSON
    /// schema subset Foxglove reads).
    #[serde(default)]
    pub collision_scale_per_s: f64,
    /// Each class pair's own efficiency over the size law's at the pair
    /// (`coupler.k0_size = "per-pair"`, or `"auto"` where it wins): the
    /// macro solver multiplies β_ij by `factor` for the pairs listed and
    /// by 1 (the size law, the model for the sizes the bed has not made)
    /// for every other pair. Empty (every recording made before it
    /// existed): the size law, or one K0, for every pair.
    #[serde(default)]
    pub pair_efficiency: Vec<PairFactor>,
}

/// One class pair's efficiency over the fed size law's (i ≤ j, classes
/// in V0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PairFactor {
    pub i: u32,
    pub j: u32,
    pub factor: f64,
}

/// The shear kernel's power of (i^⅓ + j^⅓).
pub const SHEAR_POWER: f64 = 3.0;

fn shear_power() -> f64 {
    SHEAR_POWER
}

/// Which efficiency the coupler feeds the macro solver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum K0Feed {
    /// Aggregations over predicted collisions since aggregation started.
    Cumulative,
    /// This window's aggregations over its predicted collisions.
    Latest,
    /// The chosen fit of the aggregation rate over the predicted collision
    /// rate of the window: K0(t) with the fit's form.
    Fitted,
}

/// How the rate fit is chosen among the three forms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum RateFitChoice {
    /// Corrected Akaike criterion: charges the quadratic's extra coefficient.
    Aicc,
    /// The study's rule [T6.2]: the smallest relative error.
    SmallestError,
}

/// The measured collision frequency of one class pair, cumulative from the
/// statistics start: K'_ij = N_ij / (∫N_i N_j dt / V) [T4.1–T4.3], with
/// the exact Poisson 95 % interval of the count, beside the fitted ηK_ij.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PairRate {
    pub i: u32,
    pub j: u32,
    pub collisions: u64,
    /// K'_ij, m³/s.
    pub measured_m3_per_s: f64,
    pub measured_ci95: Interval,
    /// η K_ij with the fed η, m³/s.
    pub fitted_m3_per_s: f64,
}

/// One fit of the aggregation rate (aggregations per second) over time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RateFitRecord {
    /// The fitted rate, 1/s, as a function of sim time.
    pub rate: K0Model,
    /// ‖y − f‖₂ / ‖y‖₂ [T6.2].
    pub rel_err: f64,
}

/// Step statistics of the macro solver for one interval.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SolverStats {
    /// Method and integrator, e.g. `exact-discrete/dopri5`.
    pub method: String,
    pub steps: u64,
    pub rejected_steps: u64,
    pub rhs_evals: u64,
    /// Wall time of this interval, s (not part of the replay comparison).
    pub wall_s: f64,
}

/// The macro solver's particle size distribution at `t_s`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PsdSnapshot {
    pub window: u32,
    pub t_s: f64,
    /// Pivot volumes of the grid cells, m³.
    pub pivots_m3: Vec<f64>,
    /// Number of particles in each cell (continuous).
    pub numbers: Vec<f64>,
    /// μ0 = Σ N_i, μ1 = Σ N_i x_i (m³), μ2 = Σ N_i x_i² (m⁶).
    pub mu0: f64,
    pub mu1_m3: f64,
    pub mu2_m6: f64,
    /// Volume carried past the last cell since the start, m³.
    pub volume_lost_m3: f64,
    pub solver: SolverStats,
}

/// Macro versus micro at `t_s` (the end of a window).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Comparison {
    pub window: u32,
    pub t_s: f64,
    /// Relative differences (macro − micro)/micro of μ0, μ1, μ2.
    pub rel_diff_mu0: f64,
    pub rel_diff_mu1: f64,
    pub rel_diff_mu2: f64,
    /// Σ_k |N_k^macro − N_k^micro| / Σ_k sqrt(max(N_k^micro, 1)): the L1
    /// distance in units of the micro side's Poisson noise.
    pub l1_over_poisson: f64,
    /// Per class k = 1.. : N_k^macro − N_k^micro.
    pub diff_per_class: Vec<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum LifecycleEvent {
    Started,
    Heartbeat,
    Finished,
    Failed,
    /// A peer was seen to die; `reason` names it.
    PeerLost,
    /// The coupler's receipt of a peer's last word: `reason` names the peer,
    /// `published` the messages recorded from it per channel. A peer exits
    /// only once its counts are acknowledged (or a timeout passes), so
    /// nothing it published is lost when it stops.
    Ack,
    /// The coupler's answer to a peer's `started`: every subscriber of the
    /// coupler has connected to the peer's channels (`reason` names the
    /// peer). The micro side publishes nothing else before it, because
    /// iceoryx2 0.10 drops samples sent into a full buffer whose
    /// subscriber has not connected yet.
    Attached,
    /// The coupler's verdict on a window under `coupler.micro_policy =
    /// "until-converged"`: the estimates are not yet within the tolerance,
    /// the micro side goes on (`sim_time_s` is the window's end, `reason`
    /// says what each interval is).
    MicroContinue,
    /// The verdict that ends the micro side: every estimate is within the
    /// tolerance; the micro side finishes at `sim_time_s` (the window's
    /// end) and the macro side goes on alone.
    MicroStop,
    /// Under `"bursts"`: the micro side waits after the window ending at
    /// `sim_time_s` (its own clock) while the macro side goes on alone for
    /// `burst_every_s`; a `micro_continue` for the same window starts the
    /// next burst. `reason` says why and until when.
    MicroPause,
}

/// How many messages a process published on one of its channels.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct TopicCount {
    pub topic: String,
    pub count: u64,
}

/// Lifecycle of one process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Lifecycle {
    /// `micro-dpm`, `coupler` or `macro-pbe`.
    pub process: String,
    pub event: LifecycleEvent,
    pub version: String,
    pub sim_time_s: f64,
    pub wall_time_ns: u64,
    /// Why it failed, or who was lost; empty otherwise.
    pub reason: String,
    /// Messages published before this one, per channel (on `finished`).
    pub published: Vec<TopicCount>,
    /// On `started`: the scene the process runs, as 16 hex digits of
    /// [`crate::checkpoint::scene_hash`] of its text (the coupler refuses
    /// a peer started with another scene than its own); empty otherwise.
    #[serde(default)]
    pub scene: String,
}

#[cfg(test)]
mod k0_display_tests {
    use super::*;

    #[test]
    fn k0_prints_as_a_formula() {
        assert_eq!(
            K0Model::constant(0.001011171948192371).to_string(),
            "1.0112e-3"
        );
        let lin = K0Model {
            kind: K0Kind::Linear,
            coefficients: [1e-3, -2e-5, 0.0],
        };
        assert_eq!(lin.to_string(), "1.0000e-3 − 2.000e-5 t");
        let exp = K0Model {
            kind: K0Kind::Exponential,
            coefficients: [1e-3, -0.02, 0.0],
        };
        assert_eq!(exp.to_string(), "1.0000e-3 exp(-2.000e-2 t)");
    }
}
