//! Scene files (TOML): what every process of a run reads.
//!
//! Unknown keys are errors (a typo must not silently fall back to a default),
//! and every error names the file and the key and says what to do.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use thiserror::Error;

pub use crate::bed_spec::{BedSpec, ContactModel, ContactSpec, DragChoice};

/// The scene used when none is given (`coupler live` with no argument).
pub const QUICKSTART: &str = include_str!("../../scenes/quickstart.toml");

#[derive(Debug, Error)]
#[error("{file}: {message}")]
pub struct SceneError {
    pub file: String,
    pub message: String,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    pub scene: SceneMeta,
    pub time: TimeSpec,
    pub particles: Particles,
    /// Present when `scene.model = "well-mixed"`.
    pub well_mixed: Option<WellMixed>,
    /// Present when `scene.model = "pseudo3d-bed"` or `"bed3d"`.
    pub bed: Option<BedSpec>,
    /// Collision parameters of a bed scene (the study's text when absent).
    pub contact: Option<ContactSpec>,
    #[serde(rename = "macro", default)]
    pub macro_solver: MacroSpec,
    #[serde(default)]
    pub coupler: CouplerSpec,
}

/// How the coupler fits and feeds [docs/model.md §2.4–2.5].
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CouplerSpec {
    /// Which efficiency is fed to the macro solver.
    #[serde(default = "cumulative")]
    pub k0_feed: crate::messages::K0Feed,
    /// Whether the efficiency depends on the merged volume.
    #[serde(default)]
    pub k0_size: K0Size,
    /// The collision kernel's shape fed to the macro solver.
    #[serde(default)]
    pub collision_kernel: CollisionKernel,
    /// Length of the sliding window of the second η estimate, s.
    #[serde(default = "sliding")]
    pub eta_sliding_s: f64,
    /// How the aggregation-rate fit is chosen.
    #[serde(default = "aicc")]
    pub rate_fit_choice: crate::messages::RateFitChoice,
    /// How long the micro side runs [docs/model.md §3.1].
    #[serde(default)]
    pub micro_policy: MicroPolicy,
    /// `until-converged`: the relative half-width every estimate's 95 %
    /// interval must be within (0.1: ±10 %).
    #[serde(default = "within")]
    pub converged_within: f64,
    /// `bursts`: macro-side time between a pause of the micro side and its
    /// next burst, s (a whole number of windows).
    #[serde(default = "burst_every")]
    pub burst_every_s: f64,
    /// `bursts`: statistics windows in a burst.
    #[serde(default = "burst_windows")]
    pub burst_windows: u32,
}

/// The collision kernel's shape the coupler feeds [docs/model.md §2.7].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum CollisionKernel {
    /// η (i^⅓ + j^⅓)³, η fitted: the study's.
    #[default]
    Shear,
    /// a (i^⅓ + j^⅓)^b, a and b fitted each window to the counts since
    /// the start (Poisson ML; b = 3 is the shear kernel).
    Power,
    /// Each window, whichever of the two the counts since the start support
    /// by the lower AICc (the shear kernel on a tie, and until the power
    /// law has a fit); the choice and its AICc are logged each window.
    Auto,
}

impl CollisionKernel {
    /// The scene file's word for it.
    pub fn name(self) -> &'static str {
        match self {
            CollisionKernel::Shear => "shear",
            CollisionKernel::Power => "power",
            CollisionKernel::Auto => "auto",
        }
    }
}

/// Whether the fed efficiency depends on the merged volume v = x + y
/// [docs/model.md §2.5].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum K0Size {
    /// One efficiency K0(t) for every pair: the study's factorisation.
    #[default]
    Constant,
    /// K0 (v/V0)^−α, α fitted with K0 to the merges per pair since
    /// aggregation began (Poisson ML; with `k0_feed = "cumulative"`).
    PowerLaw,
    /// The power law times each class pair's own efficiency, pooled
    /// toward the law where the pair's counts are few (beta-binomial,
    /// its strength fitted; docs/model.md §2.7); the law for the pairs
    /// the bed has not made.
    PerPair,
    /// Each window the one of `constant`, `power-law` and `per-pair`
    /// with the lowest AICc over the merges so far, the choice and its
    /// reason logged.
    Auto,
}

impl K0Size {
    pub fn name(self) -> &'static str {
        match self {
            K0Size::Constant => "constant",
            K0Size::PowerLaw => "power-law",
            K0Size::PerPair => "per-pair",
            K0Size::Auto => "auto",
        }
    }
}

/// How long the micro side runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MicroPolicy {
    /// To the scene's end.
    #[default]
    Full,
    /// Until η (and K0, when the scene aggregates) are known within
    /// `converged_within`; the macro side then goes on alone with the last
    /// η and K0(t) extrapolated.
    UntilConverged,
    /// As `until-converged`, but the micro side is paused, not stopped,
    /// and runs again for `burst_windows` windows every `burst_every_s`
    /// of macro time; a burst that the fitted η and K0 do not predict
    /// keeps it running until one does.
    Bursts,
}

impl MicroPolicy {
    pub fn name(self) -> &'static str {
        match self {
            MicroPolicy::Full => "full",
            MicroPolicy::UntilConverged => "until-converged",
            MicroPolicy::Bursts => "bursts",
        }
    }

    /// The micro side waits for the coupler's verdict after each window.
    pub fn awaits_verdicts(self) -> bool {
        self != MicroPolicy::Full
    }

    /// The policy named `name` (as the scene spells it), or `None`.
    pub fn from_name(name: &str) -> Option<Self> {
        [
            MicroPolicy::Full,
            MicroPolicy::UntilConverged,
            MicroPolicy::Bursts,
        ]
        .into_iter()
        .find(|p| p.name() == name)
    }
}

fn within() -> f64 {
    0.1
}

fn burst_every() -> f64 {
    5.0
}

fn burst_windows() -> u32 {
    2
}

fn aicc() -> crate::messages::RateFitChoice {
    crate::messages::RateFitChoice::Aicc
}

fn cumulative() -> crate::messages::K0Feed {
    crate::messages::K0Feed::Cumulative
}
fn sliding() -> f64 {
    5.0
}

impl Default for CouplerSpec {
    fn default() -> Self {
        CouplerSpec {
            k0_feed: cumulative(),
            k0_size: K0Size::Constant,
            collision_kernel: CollisionKernel::Shear,
            eta_sliding_s: sliding(),
            rate_fit_choice: aicc(),
            micro_policy: MicroPolicy::Full,
            converged_within: within(),
            burst_every_s: burst_every(),
            burst_windows: burst_windows(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneMeta {
    pub name: String,
    pub model: MicroModel,
    /// The run is a pure function of the scene and this seed.
    pub seed: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MicroModel {
    /// No geometry, no gas: the exact Marcus–Lushnikov process [docs/model.md §1].
    WellMixed,
    /// The pseudo-3D fluidized bed: hard spheres in 3D, gas in 2D [docs/model.md §2].
    #[serde(rename = "pseudo3d-bed")]
    Pseudo3dBed,
    /// The 3D fluidized bed: the same spheres, gas in 3D [docs/model.md §4].
    #[serde(rename = "bed3d")]
    Bed3d,
}

impl MicroModel {
    pub fn name(self) -> &'static str {
        match self {
            MicroModel::WellMixed => "well-mixed",
            MicroModel::Pseudo3dBed => "pseudo3d-bed",
            MicroModel::Bed3d => "bed3d",
        }
    }

    /// A fluidized bed (gas in 2D or 3D), read from `[bed]` and `[contact]`.
    pub fn is_bed(self) -> bool {
        matches!(self, MicroModel::Pseudo3dBed | MicroModel::Bed3d)
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimeSpec {
    /// End of the run, s.
    pub end_s: f64,
    /// Length of a statistics window, s.
    pub window_s: f64,
    /// Windows start here, s (the study: 5 s).
    #[serde(default)]
    pub statistics_from_s: f64,
    /// Collisions may merge from here on, s (the study: 3 s). Must not be
    /// before `statistics_from_s` and must fall on a window boundary.
    pub aggregation_from_s: f64,
    /// Every process writes a checkpoint at the first window boundary at or
    /// after each multiple of this, s of simulated time (and the micro side
    /// at the multiples within the warm-up), so that `coupler live --resume`
    /// loses at most this much of a killed run. 0: no checkpoints.
    #[serde(default = "default_checkpoint_every_s")]
    pub checkpoint_every_s: f64,
}

fn default_checkpoint_every_s() -> f64 {
    1.0
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Particles {
    /// Diameter of a class-1 particle (volume V0), m.
    pub smallest_diameter_m: f64,
    /// Particle density, kg/m³ (glass: 2500).
    #[serde(default = "glass")]
    pub density_kg_m3: f64,
    /// Initial number of particles per class, class 1 first; or, with
    /// `criterion`, `n0` and `classes`, made by the criterion.
    #[serde(default)]
    pub initial_counts: Vec<u64>,
    /// The class table's criterion [docs/model.md §4]: with `n0` and `classes`
    /// it makes `initial_counts`; beside `initial_counts` it checks them.
    #[serde(default)]
    pub criterion: Option<crate::criteria::Criterion>,
    /// Total particles of a table made by `criterion`.
    #[serde(default)]
    pub n0: Option<u64>,
    /// Classes of a table made by `criterion`.
    #[serde(default)]
    pub classes: Option<u32>,
}

impl Particles {
    /// Makes or checks `initial_counts` from `criterion`, `n0`, `classes`.
    fn resolve(&mut self) -> Result<(), String> {
        let Some(c) = self.criterion else {
            if self.n0.is_some() || self.classes.is_some() {
                return Err(
                    "`particles.n0` and `particles.classes` are only read with `particles.criterion` (equal-number, equal-length, equal-surface or equal-volume); add it or give `initial_counts`".into(),
                );
            }
            return Ok(());
        };
        if self.initial_counts.is_empty() {
            let (Some(n0), Some(classes)) = (self.n0, self.classes) else {
                return Err(format!(
                    "`particles.criterion` = \"{}\" needs `particles.n0` and `particles.classes` (or `initial_counts` to check)",
                    c.name()
                ));
            };
            if classes == 0 || classes as u64 > n0 {
                return Err(format!(
                    "`particles.classes` = {classes}: more classes than particles (`particles.n0` = {n0}) or none; every class needs a particle"
                ));
            }
            self.initial_counts = c.counts(n0, classes as usize);
            return Ok(());
        }
        let n0: u64 = self.initial_counts.iter().sum();
        let classes = self.initial_counts.len();
        for (key, given, actual) in [
            ("n0", self.n0, n0),
            ("classes", self.classes.map(u64::from), classes as u64),
        ] {
            if let Some(g) = given
                && g != actual
            {
                return Err(format!(
                    "`particles.{key}` = {g}, but `particles.initial_counts` has {actual}; make them agree or drop `particles.{key}`"
                ));
            }
        }
        let want = c.counts(n0, classes);
        if let Some(i) = (0..classes).find(|&i| want[i] != self.initial_counts[i]) {
            return Err(format!(
                "`particles.initial_counts` does not follow `particles.criterion` = \"{}\": class {} has {}, the criterion gives {} (N_i ∝ i^(-{}/3) for N0 = {n0} over {classes} classes, by largest remainder: {want:?}); fix the counts or drop `particles.criterion`",
                c.name(),
                i + 1,
                self.initial_counts[i],
                want[i],
                c.k()
            ));
        }
        Ok(())
    }
}

fn glass() -> f64 {
    2500.0
}

fn shear_power() -> f64 {
    crate::messages::SHEAR_POWER
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WellMixed {
    /// Volume of the well-mixed box, m³.
    pub volume_m3: f64,
    /// True bed parameter of the shear kernel η (x^⅓+y^⅓)³, 1/s.
    pub eta_true_per_s: f64,
    /// True power b of the collision kernel η V0 (i^⅓ + j^⅓)^b: 3
    /// (default) is the shear kernel; from 0 to 3.
    #[serde(default = "shear_power")]
    pub collision_power: f64,
    /// Probability that a collision merges the pair.
    pub success_probability: f64,
}

/// Discretisation of the population balance [docs/model.md §1.1].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PbeMethod {
    /// The discrete equation on integer classes (uniform grid only) [T2.3].
    ExactDiscrete,
    /// The study's cell average technique [T6.14–T6.22].
    CellAverage,
    /// Kumar & Ramakrishna's fixed pivot technique.
    FixedPivot,
}

impl PbeMethod {
    pub fn name(self) -> &'static str {
        match self {
            PbeMethod::ExactDiscrete => "exact-discrete",
            PbeMethod::CellAverage => "cell-average",
            PbeMethod::FixedPivot => "fixed-pivot",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GridChoice {
    /// Pivots k·V0, k = 1..cells.
    Uniform,
    /// Pivots V0·ratio^(i−1), i = 1..cells.
    Geometric,
}

/// Time integrator of the macro solver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IntegratorChoice {
    /// Explicit adaptive Tsitouras 5(4).
    Tsit45,
    /// Implicit BDF.
    Bdf,
    /// Tsit45 unless the interval is stiff, then BDF.
    Auto,
}

impl IntegratorChoice {
    pub fn name(self) -> &'static str {
        match self {
            IntegratorChoice::Tsit45 => "tsit45",
            IntegratorChoice::Bdf => "bdf",
            IntegratorChoice::Auto => "auto",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MacroSpec {
    #[serde(default = "exact")]
    pub method: PbeMethod,
    #[serde(default = "uniform")]
    pub grid: GridChoice,
    /// Number of cells at the start; 0 picks 4 × the largest initial class
    /// (at least 64) on a uniform grid, 60 on a geometric one. Either grid
    /// grows when the run needs more (docs/model.md §1.1).
    #[serde(default)]
    pub cells: u32,
    /// Ratio of neighbouring pivots of a geometric grid.
    #[serde(default = "ratio")]
    pub ratio: f64,
    #[serde(default = "auto")]
    pub integrator: IntegratorChoice,
    #[serde(default = "rtol")]
    pub rtol: f64,
    #[serde(default = "atol")]
    pub atol: f64,
    /// The run stops when more than this fraction of the volume has left the grid.
    #[serde(default = "max_lost")]
    pub max_lost_volume_fraction: f64,
}

fn exact() -> PbeMethod {
    PbeMethod::ExactDiscrete
}
fn uniform() -> GridChoice {
    GridChoice::Uniform
}
fn ratio() -> f64 {
    1.25
}
fn auto() -> IntegratorChoice {
    IntegratorChoice::Auto
}
fn rtol() -> f64 {
    1e-8
}
fn atol() -> f64 {
    1e-6
}
fn max_lost() -> f64 {
    1e-3
}

impl Default for MacroSpec {
    fn default() -> Self {
        MacroSpec {
            method: exact(),
            grid: uniform(),
            cells: 0,
            ratio: ratio(),
            integrator: auto(),
            rtol: rtol(),
            atol: atol(),
            max_lost_volume_fraction: max_lost(),
        }
    }
}

/// The largest `macro.cells`: the pair tables grow as cells².
pub const MAX_MACRO_CELLS: u32 = 4096;
/// The largest Σ i·N_i of a well-mixed start (its tables span every class
/// up to it: ~24 bytes each).
pub const MAX_WELL_MIXED_VOLUME_UNITS: u64 = 50_000_000;
/// The most particles of a bed (~1 kB each with their neighbour lists).
pub const MAX_BED_PARTICLES: u64 = 2_000_000;

/// A key whose value must be a finite number > 0; the message names it.
pub(crate) fn positive(key: &str, v: f64) -> Result<(), String> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(format!("`{key}` = {v}: must be a finite number > 0"))
    }
}

impl MacroSpec {
    /// Checks the combination; the message names the key.
    pub fn validate(&self, initial_classes: usize) -> Result<(), String> {
        positive("macro.rtol", self.rtol)?;
        positive("macro.atol", self.atol)?;
        if !(self.max_lost_volume_fraction > 0.0 && self.max_lost_volume_fraction <= 1.0) {
            return Err(format!(
                "`macro.max_lost_volume_fraction` = {}: must be in (0, 1]",
                self.max_lost_volume_fraction
            ));
        }
        if self.method == PbeMethod::ExactDiscrete && self.grid != GridChoice::Uniform {
            return Err("`macro.method` = \"exact-discrete\" needs `macro.grid` = \"uniform\" (pivots k·V0); use \"cell-average\" or \"fixed-pivot\" on a geometric grid".into());
        }
        if self.grid == GridChoice::Geometric && !(self.ratio > 1.0 && self.ratio.is_finite()) {
            return Err(format!("`macro.ratio` = {}: must be > 1", self.ratio));
        }
        if self.cells == 1 {
            return Err("`macro.cells` = 1: needs at least 2 cells (or 0 for automatic)".into());
        }
        if self.cells > MAX_MACRO_CELLS {
            return Err(format!(
                "`macro.cells` = {}: at most {MAX_MACRO_CELLS} (the solver's pair tables grow as cells²; a geometric grid reaches far with fewer cells)",
                self.cells
            ));
        }
        if self.grid == GridChoice::Uniform
            && self.cells != 0
            && (self.cells as usize) < initial_classes
        {
            return Err(format!(
                "`macro.cells` = {}: smaller than the {initial_classes} initial classes; raise it or set 0 for automatic",
                self.cells
            ));
        }
        Ok(())
    }

    /// Number of cells for a start with `initial_classes` classes.
    pub fn cells_for(&self, initial_classes: usize) -> usize {
        match (self.cells, self.grid) {
            (0, GridChoice::Uniform) => (4 * initial_classes).max(64),
            (0, GridChoice::Geometric) => 60,
            (n, _) => n as usize,
        }
    }
}

impl Scene {
    /// Reads and checks a scene file.
    pub fn from_file(path: &Path) -> Result<Self, SceneError> {
        let text = read_scene_text(path)?;
        Self::from_toml(&path.display().to_string(), &text)
    }

    /// Parses and checks scene text; `file` names it in errors.
    pub fn from_toml(file: &str, text: &str) -> Result<Self, SceneError> {
        let err = |message: String| SceneError {
            file: file.to_owned(),
            message,
        };
        let mut scene: Scene =
            toml::from_str(text).map_err(|e| err(e.to_string().trim_end().to_owned()))?;
        scene.particles.resolve().map_err(err)?;
        scene.validate().map_err(err)?;
        Ok(scene)
    }

    /// Checks a scene (done by [`Scene::from_toml`]; again after a
    /// program edits one); the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        self.validate_time()?;
        self.validate_particles()?;
        self.validate_model_tables()?;
        self.macro_solver
            .validate(self.particles.initial_counts.len())?;
        self.validate_coupler()
    }

    /// `[time]`: the span, the windows, when statistics and aggregation
    /// start and how often to checkpoint.
    fn validate_time(&self) -> Result<(), String> {
        let t = &self.time;
        positive("time.end_s", t.end_s)?;
        positive("time.window_s", t.window_s)?;
        if !(t.statistics_from_s.is_finite()
            && t.statistics_from_s >= 0.0
            && t.statistics_from_s < t.end_s)
        {
            return Err(format!(
                "`time.statistics_from_s` = {}: must be in [0, time.end_s = {})",
                t.statistics_from_s, t.end_s
            ));
        }
        if !(t.aggregation_from_s.is_finite() && t.aggregation_from_s >= t.statistics_from_s) {
            return Err(format!(
                "`time.aggregation_from_s` = {}: must be ≥ time.statistics_from_s = {} (the macro solver starts from the class numbers at the first window)",
                t.aggregation_from_s, t.statistics_from_s
            ));
        }
        let k = (t.aggregation_from_s - t.statistics_from_s) / t.window_s;
        if t.aggregation_from_s < t.end_s && (k - k.round()).abs() > 1e-9 {
            return Err(format!(
                "`time.aggregation_from_s` = {}: must fall on a window boundary (statistics_from_s + k · window_s)",
                t.aggregation_from_s
            ));
        }
        if !(t.checkpoint_every_s.is_finite() && t.checkpoint_every_s >= 0.0) {
            return Err(format!(
                "`time.checkpoint_every_s` = {}: must be a finite number ≥ 0 (0: no checkpoints)",
                t.checkpoint_every_s
            ));
        }
        let w = (t.end_s - t.statistics_from_s) / t.window_s;
        if (w - w.round()).abs() > 1e-9 {
            return Err(format!(
                "`time.end_s` = {}: end_s − statistics_from_s must be a whole number of windows of {} s",
                t.end_s, t.window_s
            ));
        }
        Ok(())
    }

    /// `[particles]`: the smallest size, the density and the counts, within
    /// what the scene's micro model can hold.
    fn validate_particles(&self) -> Result<(), String> {
        let p = &self.particles;
        positive("particles.smallest_diameter_m", p.smallest_diameter_m)?;
        let v0 = self.v0_m3();
        if !(v0.is_normal() && (v0 * f64::from(u32::MAX)).is_finite()) {
            return Err(format!(
                "`particles.smallest_diameter_m` = {}: its volume π d³/6 = {v0:e} m³ is not a usable number (use SI metres, e.g. 1.0e-3)",
                p.smallest_diameter_m
            ));
        }
        positive("particles.density_kg_m3", p.density_kg_m3)?;
        let total = p
            .initial_counts
            .iter()
            .try_fold(0u64, |a, &n| a.checked_add(n))
            .ok_or("`particles.initial_counts`: the counts add up to more than 2^64")?;
        if total < 2 {
            return Err("`particles.initial_counts`: needs at least two particles in all".into());
        }
        // Σ i N_i: the largest class the particles could merge into
        let volume_units = p
            .initial_counts
            .iter()
            .enumerate()
            .try_fold(0u64, |a, (i, &n)| {
                a.checked_add(n.checked_mul(i as u64 + 1)?)
            })
            .unwrap_or(u64::MAX);
        match self.scene.model {
            MicroModel::WellMixed if volume_units > MAX_WELL_MIXED_VOLUME_UNITS => {
                return Err(format!(
                    "`particles.initial_counts`: Σ i·N_i = {volume_units} smallest volumes, at most {MAX_WELL_MIXED_VOLUME_UNITS} for the well-mixed sampler (it keeps tables over every class the particles could merge into)"
                ));
            }
            MicroModel::Pseudo3dBed | MicroModel::Bed3d if total > MAX_BED_PARTICLES => {
                return Err(format!(
                    "`particles.initial_counts`: {total} particles, at most {MAX_BED_PARTICLES} in a bed"
                ));
            }
            _ => {}
        }
        Ok(())
    }

    /// The model's own table (`[well_mixed]`, or `[bed]` and `[contact]`),
    /// and no table the model does not read.
    fn validate_model_tables(&self) -> Result<(), String> {
        let p = &self.particles;
        match self.scene.model {
            MicroModel::WellMixed => {
                let w = self.well_mixed.as_ref().ok_or(
                    "`scene.model` = \"well-mixed\" needs a [well_mixed] table with volume_m3, eta_true_per_s and success_probability",
                )?;
                positive("well_mixed.volume_m3", w.volume_m3)?;
                positive("well_mixed.eta_true_per_s", w.eta_true_per_s)?;
                if !(0.0..=crate::messages::SHEAR_POWER).contains(&w.collision_power) {
                    return Err(format!(
                        "`well_mixed.collision_power` = {}: must be from 0 to 3 (the exact sampler bounds (i^⅓ + j^⅓)^b by 4 (i + j), true for b ≤ 3 only; 3 is the shear kernel)",
                        w.collision_power
                    ));
                }
                if !(0.0..=1.0).contains(&w.success_probability) {
                    return Err(format!(
                        "`well_mixed.success_probability` = {}: must be in [0, 1]",
                        w.success_probability
                    ));
                }
            }
            MicroModel::Pseudo3dBed | MicroModel::Bed3d => {
                let b = self.bed.as_ref().ok_or_else(|| {
                    format!(
                        "`scene.model` = \"{}\" needs a [bed] table (width_m, height_m, depth_m, cells_x, cells_z, inflow_m_s, ...); see scenes/pseudo3d-*.toml and scenes/bed3d-*.toml",
                        self.scene.model.name()
                    )
                })?;
                b.validate(
                    p.smallest_diameter_m,
                    p.initial_counts.len(),
                    self.scene.model == MicroModel::Bed3d,
                )?;
                let smallest_class = p.initial_counts.iter().position(|&n| n > 0).unwrap_or(0) + 1;
                self.contact_spec()
                    .validate(p.density_kg_m3 * self.v0_m3() * smallest_class as f64)?;
            }
        }
        if self.scene.model != MicroModel::WellMixed && self.well_mixed.is_some() {
            return Err(format!(
                "[well_mixed] is only read when `scene.model` = \"well-mixed\" (here \"{}\"); remove it",
                self.scene.model.name()
            ));
        }
        if !self.scene.model.is_bed() && (self.bed.is_some() || self.contact.is_some()) {
            return Err(format!(
                "[bed] and [contact] are only read when `scene.model` = \"pseudo3d-bed\" or \"bed3d\" (here \"{}\"); remove them",
                self.scene.model.name()
            ));
        }
        Ok(())
    }

    /// `[coupler]`: the sliding η span, the K0 feed and size law, the
    /// convergence target and the bursts.
    fn validate_coupler(&self) -> Result<(), String> {
        positive("coupler.eta_sliding_s", self.coupler.eta_sliding_s)?;
        let size = self.coupler.k0_size;
        if size != K0Size::Constant && self.coupler.k0_feed != crate::messages::K0Feed::Cumulative {
            return Err(format!(
                "`coupler.k0_size` = \"{}\" fits the size law to the merges since aggregation began, with `coupler.k0_feed` = \"cumulative\" (this scene has \"{}\"): set k0_feed to \"cumulative\" or k0_size to \"constant\"",
                size.name(),
                format!("{:?}", self.coupler.k0_feed).to_lowercase()
            ));
        }
        let kernel = self.coupler.collision_kernel;
        if kernel != CollisionKernel::Shear {
            let name = kernel.name();
            if self.coupler.k0_size != K0Size::Constant {
                return Err(format!(
                    "`coupler.collision_kernel` = \"{name}\" feeds one efficiency for every pair, so it does not go with `coupler.k0_size` = \"{}\": set one of them back (collision_kernel \"shear\" or k0_size \"constant\")",
                    self.coupler.k0_size.name()
                ));
            }
            if self.coupler.k0_feed != crate::messages::K0Feed::Cumulative {
                return Err(format!(
                    "`coupler.collision_kernel` = \"{name}\" feeds the cumulative efficiency against the fitted kernel's collisions, with `coupler.k0_feed` = \"cumulative\" (this scene has \"{}\"): set k0_feed to \"cumulative\" or collision_kernel to \"shear\"",
                    format!("{:?}", self.coupler.k0_feed).to_lowercase()
                ));
            }
        }
        let w = self.coupler.converged_within;
        if !(w > 0.0 && w < 1.0) {
            return Err(format!(
                "`coupler.converged_within` = {w}: the relative half-width wanted of each interval must be between 0 and 1 (0.1 for ±10 %)"
            ));
        }
        let every = self.coupler.burst_every_s / self.time.window_s;
        let bursts = self.coupler.micro_policy == MicroPolicy::Bursts;
        if bursts
            && !(every.is_finite() && every >= 1.0 - 1e-9 && (every - every.round()).abs() < 1e-9)
        {
            return Err(format!(
                "`coupler.burst_every_s` = {}: must be a whole number (≥ 1) of windows of `time.window_s` = {} s",
                self.coupler.burst_every_s, self.time.window_s
            ));
        }
        if bursts && self.coupler.burst_windows == 0 {
            return Err("`coupler.burst_windows` = 0: a burst needs at least one window".into());
        }
        Ok(())
    }

    /// `bursts`: the macro side's windows between a pause and a burst.
    pub fn burst_every_windows(&self) -> u32 {
        (self.coupler.burst_every_s / self.time.window_s).round() as u32
    }

    /// Volume of a class-1 particle, m³.
    pub fn v0_m3(&self) -> f64 {
        std::f64::consts::PI / 6.0 * self.particles.smallest_diameter_m.powi(3)
    }

    /// Volume of all the initial particles, Σ_k N_k k V0, m³.
    pub fn solids_volume_m3(&self) -> f64 {
        let v0 = self.v0_m3();
        self.particles
            .initial_counts
            .iter()
            .enumerate()
            .map(|(k, &n)| n as f64 * (k + 1) as f64 * v0)
            .sum()
    }

    /// The collision parameters: `[contact]`, or the study's text.
    pub fn contact_spec(&self) -> ContactSpec {
        self.contact.clone().unwrap_or(ContactSpec::STUDY_TEXT)
    }

    /// Number of statistics windows.
    pub fn windows(&self) -> u32 {
        ((self.time.end_s - self.time.statistics_from_s) / self.time.window_s).round() as u32
    }

    /// Start of window `k`, s.
    pub fn window_start_s(&self, k: u32) -> f64 {
        self.time.statistics_from_s + k as f64 * self.time.window_s
    }

    /// Whether the processes checkpoint after window `k` (0-based): the
    /// window ends at or crosses a multiple of `time.checkpoint_every_s`.
    /// Never after the last window (the run is done).
    pub fn checkpoint_after_window(&self, k: u32) -> bool {
        let every = self.time.checkpoint_every_s;
        if every <= 0.0 || k + 1 >= self.windows() {
            return false;
        }
        let n = |t: f64| (t / every + 1e-9).floor();
        n(self.window_start_s(k + 1)) > n(self.window_start_s(k))
    }

    /// The warm-up's checkpoint times (multiples of
    /// `time.checkpoint_every_s` before `time.statistics_from_s`), s.
    pub fn warm_up_checkpoints_s(&self) -> Vec<f64> {
        let every = self.time.checkpoint_every_s;
        if every <= 0.0 {
            return Vec::new();
        }
        (1..)
            .map(|m| m as f64 * every)
            .take_while(|&t| t < self.time.statistics_from_s - 1e-9 * every)
            .collect()
    }

    /// Number of cells of the macro grid.
    pub fn macro_cells(&self) -> usize {
        self.macro_solver
            .cells_for(self.particles.initial_counts.len())
    }
}

/// A scene given on the command line, or the embedded quickstart.
#[derive(Debug, Clone)]
pub struct SceneSource {
    pub path: Option<PathBuf>,
    pub text: String,
    pub scene: Scene,
}

/// A scene file's text: a regular file of UTF-8.
fn read_scene_text(path: &Path) -> Result<String, SceneError> {
    let err = |message: String| SceneError {
        file: path.display().to_string(),
        message,
    };
    let bytes = crate::read_input_file(path)
        .map_err(|e| err(format!("cannot read the scene file: {e}")))?;
    String::from_utf8(bytes).map_err(|e| err(format!("the scene file is not UTF-8 text: {e}")))
}

impl SceneSource {
    pub fn load(path: Option<&Path>) -> Result<Self, SceneError> {
        match path {
            Some(p) => {
                let text = read_scene_text(p)?;
                let scene = Scene::from_toml(&p.display().to_string(), &text)?;
                Ok(SceneSource {
                    path: Some(p.to_owned()),
                    text,
                    scene,
                })
            }
            None => Ok(SceneSource {
                path: None,
                text: QUICKSTART.to_owned(),
                scene: Scene::from_toml("<embedded quickstart>", QUICKSTART)?,
            }),
        }
    }

    pub fn display_name(&self) -> String {
        self.path
            .as_ref()
            .map(|p| crate::terminal::shown_path(p))
            .unwrap_or_else(|| "<embedded quickstart>".into())
    }

    /// The scene with keys of `[coupler]` set from the command line (e.g.
    /// `("micro_policy", "until-converged".into())`), the rest of the text
    /// and its comments kept: the text written into the run's folder and
    /// its recording, so that both say what the run did.
    pub fn with_coupler_keys(self, keys: &[(&str, toml_edit::Value)]) -> Result<Self, SceneError> {
        if keys.is_empty() {
            return Ok(self);
        }
        let name = self.display_name();
        let err = |message: String| SceneError {
            file: name.clone(),
            message,
        };
        let mut doc: toml_edit::DocumentMut = self
            .text
            .parse()
            .map_err(|e| err(format!("not TOML: {e}")))?;
        if !doc.contains_key("coupler") {
            doc["coupler"] = toml_edit::table();
        }
        let Some(table) = doc["coupler"].as_table_like_mut() else {
            return Err(err("`coupler` is not a table".into()));
        };
        for (key, value) in keys {
            table.insert(key, toml_edit::Item::Value(value.clone()));
        }
        let text = doc.to_string();
        let scene = Scene::from_toml(&name, &text)?;
        Ok(SceneSource {
            path: self.path,
            text,
            scene,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_quickstart_parses() {
        let s = Scene::from_toml("q", QUICKSTART).unwrap();
        assert!(s.windows() >= 2);
    }

    /// `k0_size = "power-law"` goes with the cumulative feed; with another
    /// the scene is refused, naming both keys and the fix.
    #[test]
    fn the_size_law_needs_the_cumulative_feed() {
        let with = |size: &str, feed: &str| {
            Scene::from_toml(
                "q",
                &format!("{QUICKSTART}\n[coupler]\nk0_size = \"{size}\"\nk0_feed = \"{feed}\"\n"),
            )
        };
        assert_eq!(
            with("power-law", "cumulative").unwrap().coupler.k0_size,
            K0Size::PowerLaw
        );
        assert!(with("constant", "latest").is_ok());
        let e = with("power-law", "latest").unwrap_err().to_string();
        assert!(
            e.contains("coupler.k0_size")
                && e.contains("\"latest\"")
                && e.contains("set k0_feed to \"cumulative\""),
            "{e}"
        );
        assert!(with("powerlaw", "cumulative").is_err(), "an unknown value");
    }

    /// `collision_kernel = "power"` is read, goes with the cumulative,
    /// size-independent K0, and is refused with the others, naming both
    /// keys and the fix.
    #[test]
    fn the_power_collision_kernel_goes_with_one_cumulative_k0() {
        for kernel in [CollisionKernel::Power, CollisionKernel::Auto] {
            let name = kernel.name();
            let with = |extra: &str| {
                Scene::from_toml(
                    "t",
                    &format!("{QUICKSTART}\n[coupler]\ncollision_kernel = \"{name}\"\n{extra}"),
                )
            };
            assert_eq!(with("").unwrap().coupler.collision_kernel, kernel);
            let e = with("k0_size = \"power-law\"").unwrap_err().to_string();
            assert!(
                e.contains(&format!("`coupler.collision_kernel` = \"{name}\""))
                    && e.contains("coupler.k0_size"),
                "{e}"
            );
            let e = with("k0_feed = \"latest\"").unwrap_err().to_string();
            assert!(
                e.contains("coupler.collision_kernel")
                    && e.contains("\"latest\"")
                    && e.contains("set k0_feed to \"cumulative\""),
                "{e}"
            );
        }
        assert_eq!(
            Scene::from_toml("t", QUICKSTART)
                .unwrap()
                .coupler
                .collision_kernel,
            CollisionKernel::Shear
        );
    }

    /// The bursts keys are read under `bursts` only: a `burst_every_s`
    /// that is not a whole number of windows is fine otherwise, and
    /// refused, naming the key, under it.
    #[test]
    fn the_burst_keys_are_checked_under_bursts_only() {
        let with = |policy: &str, every: f64| {
            Scene::from_toml(
                "q",
                &format!(
                    "{QUICKSTART}\n[coupler]\nmicro_policy = \"{policy}\"\nburst_every_s = {every}\n"
                ),
            )
        };
        assert!(with("full", 1.25).is_ok());
        assert!(with("until-converged", 1.25).is_ok());
        let e = with("bursts", 1.25).unwrap_err().to_string();
        assert!(
            e.contains("coupler.burst_every_s") && e.contains("0.5 s"),
            "{e}"
        );
        assert_eq!(with("bursts", 2.0).unwrap().burst_every_windows(), 4);
    }

    /// A key set from the command line replaces the file's, or is added
    /// with its table; the comments stay.
    #[test]
    fn coupler_keys_from_the_command_line_go_into_the_text() {
        let src = SceneSource::load(None).unwrap();
        assert_eq!(src.scene.coupler.micro_policy, MicroPolicy::Full);
        let set = src
            .with_coupler_keys(&[
                ("micro_policy", "until-converged".into()),
                ("converged_within", 0.05.into()),
            ])
            .unwrap();
        assert_eq!(set.scene.coupler.micro_policy, MicroPolicy::UntilConverged);
        assert_eq!(set.scene.coupler.converged_within, 0.05);
        let again = Scene::from_toml("t", &set.text).unwrap();
        assert_eq!(again, set.scene);
        assert!(set.text.contains('#'), "the comments are kept");
        let twice = set
            .with_coupler_keys(&[("converged_within", 0.2.into())])
            .unwrap();
        assert_eq!(twice.scene.coupler.converged_within, 0.2);
        assert_eq!(twice.text.matches("converged_within").count(), 1);
        let bad = SceneSource::load(None)
            .unwrap()
            .with_coupler_keys(&[("micro_policy", "sometimes".into())])
            .unwrap_err()
            .to_string();
        assert!(
            bad.contains("micro_policy") || bad.contains("sometimes"),
            "{bad}"
        );
    }

    #[test]
    fn a_typo_names_the_key() {
        let bad = QUICKSTART.replace("window_s", "windw_s");
        let e = Scene::from_toml("q.toml", &bad).unwrap_err().to_string();
        assert!(e.starts_with("q.toml: ") && e.contains("windw_s"), "{e}");
    }

    #[test]
    fn a_negative_volume_names_the_key() {
        let bad = QUICKSTART.replace("volume_m3 = ", "volume_m3 = -");
        let e = Scene::from_toml("q.toml", &bad).unwrap_err().to_string();
        assert!(e.contains("well_mixed.volume_m3"), "{e}");
    }
}
