//! Advances the size distribution over each kernel update's interval and
//! watches for the ways a run goes wrong.

use std::time::Instant;

use schemas::messages::{ClassCount, K0Model, KernelUpdate, PsdSnapshot, SolverStats};
use schemas::scene::{GridChoice, MacroSpec};
use thiserror::Error;

use crate::grid::{Grid, GridError};
use crate::integrate::{Integrator, Tolerances, integrate};
use crate::kernels::Shape;
use crate::scheme::{Method, NeedsUniformGrid, Scheme};

#[derive(Debug, Error, PartialEq)]
pub enum SolveError {
    #[error(transparent)]
    Grid(#[from] GridError),
    #[error(transparent)]
    Method(#[from] NeedsUniformGrid),
    #[error(
        "kernel update {window} starts at t = {t0_s} s but the solver is at t = {t_s} s (an update is missing)"
    )]
    Gap { window: u32, t0_s: f64, t_s: f64 },
    #[error("kernel update {window}: {what} = {value} is not a finite number ≥ 0")]
    BadKernel {
        window: u32,
        what: &'static str,
        value: f64,
    },
    #[error("integration over [{t0_s}, {t1_s}) s failed: {detail}")]
    Integration {
        t0_s: f64,
        t1_s: f64,
        detail: String,
    },
    #[error("at t = {t_s} s, cell {cell}: N = {value} ({what})")]
    BadState {
        t_s: f64,
        cell: usize,
        value: f64,
        what: &'static str,
    },
    #[error(
        "a checkpoint holds {numbers} numbers for a grid of {cells} cells (and the lost volume)"
    )]
    BadCheckpoint { numbers: usize, cells: usize },
    #[error(
        "at t = {t_s} s, {percent:.3} % of the volume has left the grid past cell {cells} (limit {limit_percent} %): \
the grid is too short for this run, or the kernel has gelled (product-like kernels past t_g = 1/(β μ2(0))); \
the numbers would look fine but no longer keep volume"
    )]
    VolumeLost {
        t_s: f64,
        percent: f64,
        cells: usize,
        limit_percent: f64,
    },
}

/// Everything that defines a solver, from the scene's `[macro]` table.
#[derive(Debug, Clone, PartialEq)]
pub struct SolverConfig {
    pub method: Method,
    pub grid: GridChoice,
    pub cells: usize,
    pub ratio: f64,
    pub integrator: Integrator,
    pub tol: Tolerances,
    pub max_lost_volume_fraction: f64,
}

impl SolverConfig {
    pub fn from_spec(spec: &MacroSpec, initial_classes: usize) -> Self {
        SolverConfig {
            method: spec.method,
            grid: spec.grid,
            cells: spec.cells_for(initial_classes),
            ratio: spec.ratio,
            integrator: spec.integrator,
            tol: Tolerances {
                rtol: spec.rtol,
                atol: spec.atol,
            },
            max_lost_volume_fraction: spec.max_lost_volume_fraction,
        }
    }

    pub fn grid(&self, v0_m3: f64) -> Result<Grid, GridError> {
        match self.grid {
            GridChoice::Uniform => Grid::uniform(self.cells, v0_m3),
            GridChoice::Geometric => Grid::geometric(self.cells, self.ratio, v0_m3),
        }
    }

    /// e.g. `cell-average/geometric(r=1.25)x60`.
    pub fn label(&self) -> String {
        match self.grid {
            GridChoice::Uniform => format!("{}/uniform x{}", self.method.name(), self.cells),
            GridChoice::Geometric => format!(
                "{}/geometric(r={})x{}",
                self.method.name(),
                self.ratio,
                self.cells
            ),
        }
    }
}

/// The rate constants of one interval: β_jk(t) = K0(t) · c · shape(x_j, x_k) / V_bed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rate {
    pub k0: K0Model,
    /// The kernel's coefficient c (η for the shear kernel), in the units that
    /// make c · shape m³/s.
    pub coefficient: f64,
    pub bed_volume_m3: f64,
}

impl Rate {
    pub fn scale(&self, t_s: f64) -> f64 {
        self.k0.at(t_s) * self.coefficient / self.bed_volume_m3
    }
}

/// An interval that carries more than this share of the volume past the
/// grid's last cell is redone on a longer grid (1/1000 of the default
/// failure limit, `macro.max_lost_volume_fraction` = 1e-3).
pub const GROW_AT_LOST_FRACTION: f64 = 1e-6;
const MAX_CELLS: usize = schemas::scene::MAX_MACRO_CELLS as usize;

/// What a checkpoint keeps of a solver: with its configuration this is
/// all of it (the pair tables are rebuilt from the grid, and each interval
/// starts the integrator afresh).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SolverState {
    /// Cells in use (a uniform grid may have grown).
    pub cells: usize,
    pub t_s: f64,
    /// Cell numbers, then the volume lost in units of V0.
    pub y: Vec<f64>,
    pub initial_volume_m3: f64,
}

/// One integration over an interval: its statistics, and where it
/// stopped early (the volume off the grid reached the limit given).
struct IntervalRun {
    stats: SolverStats,
    stopped_at_s: Option<f64>,
}

/// The largest class of a run's start (the classes the grid must hold).
pub fn classes(run: &schemas::messages::RunDescription) -> usize {
    run.initial
        .iter()
        .map(|c| c.class as usize)
        .max()
        .unwrap_or(1)
}

/// The solver for a run, from the `[macro]` settings and the run's start:
/// the shear shape from the statistics start, as `macro-pbe` builds it
/// for a live run (and `coupler refeed` in hindsight).
pub fn solver_for(
    spec: &MacroSpec,
    run: &schemas::messages::RunDescription,
) -> Result<PbeSolver, SolveError> {
    let config = SolverConfig::from_spec(spec, classes(run));
    PbeSolver::new(
        config,
        Shape::Shear,
        run.v0_m3,
        run.statistics_from_s,
        &run.initial,
    )
}

/// The macro solver's state.
pub struct PbeSolver {
    config: SolverConfig,
    scheme: Scheme,
    t_s: f64,
    /// Cell numbers, then the volume lost in units of V0.
    y: Vec<f64>,
    initial_volume_m3: f64,
}

impl PbeSolver {
    /// A solver for `shape` starting at `t0_s` from the micro side's classes.
    pub fn new(
        config: SolverConfig,
        shape: Shape,
        v0_m3: f64,
        t0_s: f64,
        initial: &[ClassCount],
    ) -> Result<Self, SolveError> {
        let grid = config.grid(v0_m3)?;
        let mut y = grid.transfer(initial)?;
        y.push(0.0);
        let scheme = Scheme::new(config.method, grid, shape)?;
        Self::with_state(config, scheme, t0_s, y)
    }

    /// A solver from cell numbers given directly on the grid (`numbers.len()` = cells).
    pub fn from_numbers(
        config: SolverConfig,
        shape: Shape,
        v0_m3: f64,
        t0_s: f64,
        numbers: &[f64],
    ) -> Result<Self, SolveError> {
        let grid = config.grid(v0_m3)?;
        let mut y = numbers.to_vec();
        y.resize(grid.cells(), 0.0);
        y.push(0.0);
        let scheme = Scheme::new(config.method, grid, shape)?;
        Self::with_state(config, scheme, t0_s, y)
    }

    fn with_state(
        config: SolverConfig,
        scheme: Scheme,
        t_s: f64,
        y: Vec<f64>,
    ) -> Result<Self, SolveError> {
        let initial_volume_m3 = y.iter().zip(&scheme.grid.pivots).map(|(n, x)| n * x).sum();
        Ok(PbeSolver {
            config,
            scheme,
            t_s,
            y,
            initial_volume_m3,
        })
    }

    pub fn time_s(&self) -> f64 {
        self.t_s
    }

    /// The state a checkpoint keeps.
    pub fn state(&self) -> SolverState {
        SolverState {
            cells: self.scheme.cells(),
            t_s: self.t_s,
            y: self.y.clone(),
            initial_volume_m3: self.initial_volume_m3,
        }
    }

    /// A solver from a checkpoint's state, with the run's configuration.
    pub fn from_state(
        mut config: SolverConfig,
        shape: Shape,
        v0_m3: f64,
        state: SolverState,
    ) -> Result<Self, SolveError> {
        config.cells = state.cells;
        let grid = config.grid(v0_m3)?;
        let scheme = Scheme::new(config.method, grid, shape)?;
        if state.y.len() != scheme.cells() + 1 {
            return Err(SolveError::BadCheckpoint {
                numbers: state.y.len(),
                cells: scheme.cells(),
            });
        }
        Ok(PbeSolver {
            config,
            scheme,
            t_s: state.t_s,
            y: state.y,
            initial_volume_m3: state.initial_volume_m3,
        })
    }

    pub fn grid(&self) -> &Grid {
        &self.scheme.grid
    }

    /// The method and the grid now in use (it may have grown), e.g.
    /// `exact-discrete/uniform x128`.
    pub fn config_label(&self) -> String {
        self.config.label()
    }

    pub fn numbers(&self) -> &[f64] {
        &self.y[..self.scheme.cells()]
    }

    /// Integrates to `t1_s` with `rate`; returns the step statistics.
    ///
    /// A grid grows when it is too short: an interval that carries more
    /// than [`GROW_AT_LOST_FRACTION`] of the volume past the last cell is
    /// redone from its start on a longer grid (twice the cells, at most
    /// what [`PbeSolver::growth_room`] allows; pivots and edges of the old
    /// cells are unchanged, the new ones start empty), so a run is not
    /// lost to a grid sized at its start. What no grid holds (gelation)
    /// still ends in [`SolveError::VolumeLost`]. The decisions depend on
    /// the state alone, so a replay grows the grid where the live run did;
    /// each snapshot's `solver.method` names the cells in use.
    pub fn advance_to(&mut self, t1_s: f64, rate: Rate) -> Result<SolverStats, SolveError> {
        let started = Instant::now();
        let mut saved = self.y.clone();
        let mut wasted = 0u64;
        loop {
            let cells = self.scheme.cells();
            let room = self.growth_room();
            // the thresholds in the state's unit (V0) for the integrator's
            // event: where the run fails, and where a grid that can grow does
            let per_v0 = self.initial_volume_m3 / self.scheme.grid.v0_m3;
            let fail_at = self.config.max_lost_volume_fraction * per_v0;
            let grow_at = self.y[cells] + GROW_AT_LOST_FRACTION * per_v0;
            let can_grow = room > cells;
            let stop = if can_grow {
                fail_at.min(grow_at)
            } else {
                fail_at
            };
            let mut stats = self.integrate_interval(t1_s, rate, stop)?;
            if let Some(t_stop) = stats.stopped_at_s {
                if can_grow {
                    wasted += stats.stats.rhs_evals;
                    self.y = saved.clone();
                    self.grow((2 * cells).min(room))?;
                    // the interval's start on the longer grid: a second
                    // growth inside the same interval starts from it
                    saved = self.y.clone();
                    continue;
                }
                // the limit is crossed at t_stop: stop there, whatever
                // the interval's length
                self.t_s = t_stop;
                return Err(SolveError::VolumeLost {
                    t_s: t_stop,
                    percent: 100.0 * self.volume_lost_m3() / self.initial_volume_m3,
                    cells,
                    limit_percent: 100.0 * self.config.max_lost_volume_fraction,
                });
            }
            stats.stats.rhs_evals += wasted;
            self.t_s = t1_s;
            self.check_state()?;
            stats.stats.wall_s = started.elapsed().as_secs_f64();
            return Ok(stats.stats);
        }
    }

    /// The most cells a grid may grow to: enough that its last pivot
    /// holds a particle of all the volume merged (Σ k N_k in units of V0,
    /// when the numbers are particle counts; no particle is larger), and
    /// no more than the solver's limit. On a geometric grid of ratio r
    /// that is ⌈log_r Σ k N_k⌉ + 1 cells, so a method that drops volume at
    /// the grid's end (fixed pivot) grows it only that far.
    fn growth_room(&self) -> usize {
        let units: f64 = self
            .numbers()
            .iter()
            .enumerate()
            .map(|(k, n)| match self.config.grid {
                GridChoice::Uniform => (k + 1) as f64 * n,
                GridChoice::Geometric => self.scheme.grid.pivots[k] / self.scheme.grid.v0_m3 * n,
            })
            .sum();
        let cells = match self.config.grid {
            GridChoice::Uniform => units.ceil(),
            GridChoice::Geometric => (units.max(1.0).ln() / self.config.ratio.ln()).ceil() + 1.0,
        };
        (cells.max(0.0) as usize).min(MAX_CELLS)
    }

    /// The grid extended to `cells` cells, the state carried over exactly
    /// (the new cells empty, the volume lost so far kept).
    fn grow(&mut self, cells: usize) -> Result<(), SolveError> {
        let old = self.scheme.cells();
        let lost = self.y[old];
        self.config.cells = cells;
        let grid = self.config.grid(self.scheme.grid.v0_m3)?;
        self.scheme = Scheme::with_kernel(
            self.config.method,
            grid,
            self.scheme.shape,
            self.scheme.size_exponent,
            self.scheme.collision_exponent,
            &self.scheme.pair_factors,
        )?;
        self.y.truncate(old);
        self.y.resize(cells, 0.0);
        self.y.push(lost);
        Ok(())
    }

    /// One integration over [t, t1) on the current grid, without the
    /// checks; it stops early where the volume off the grid reaches
    /// `stop_lost_v0` (in V0).
    fn integrate_interval(
        &mut self,
        t1_s: f64,
        rate: Rate,
        stop_lost_v0: f64,
    ) -> Result<IntervalRun, SolveError> {
        let t0 = self.t_s;
        let mut out = IntervalRun {
            stats: SolverStats {
                method: format!("{}/{}", self.config.label(), self.config.integrator.name()),
                steps: 0,
                rejected_steps: 0,
                rhs_evals: 0,
                wall_s: 0.0,
            },
            stopped_at_s: None,
        };
        if rate.scale(t0) != 0.0 || rate.scale(t1_s) != 0.0 {
            let scale = |t: f64| rate.scale(t);
            let steps = integrate(
                &self.scheme,
                &scale,
                &mut self.y,
                t0..t1_s,
                self.config.tol,
                self.config.integrator,
                Some(stop_lost_v0),
            )
            .map_err(|detail| SolveError::Integration {
                t0_s: t0,
                t1_s,
                detail,
            })?;
            out.stats.method = format!("{}/{}", self.config.label(), steps.integrator.name());
            out.stats.steps = steps.steps;
            out.stats.rejected_steps = steps.rejected;
            out.stats.rhs_evals = steps.rhs_evals;
            out.stopped_at_s = steps.stopped_at_s;
        }
        Ok(out)
    }

    /// Integrates over a kernel update's interval [t0, t1) with the shear
    /// kernel it carries and returns the snapshot at t1.
    pub fn advance(&mut self, update: &KernelUpdate) -> Result<PsdSnapshot, SolveError> {
        let w = update.window;
        if (update.t0_s - self.t_s).abs() > 1e-9 * self.t_s.abs().max(1.0) {
            return Err(SolveError::Gap {
                window: w,
                t0_s: update.t0_s,
                t_s: self.t_s,
            });
        }
        for (what, value) in [
            ("eta_per_s", update.eta_per_s),
            ("k0 at t0", update.k0.at(update.t0_s)),
            ("k0 at t1", update.k0.at(update.t1_s)),
            ("bed_volume_m3", update.bed_volume_m3),
            // any sign is a law, but not a non-finite one
            ("k0_size_exponent", update.k0_size_exponent.abs()),
            ("collision_exponent", update.collision_exponent.abs()),
            ("collision_scale_per_s", update.collision_scale_per_s),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(SolveError::BadKernel {
                    window: w,
                    what,
                    value,
                });
            }
        }
        if let Some(p) = update
            .pair_efficiency
            .iter()
            .find(|p| !(p.factor.is_finite() && p.factor >= 0.0))
        {
            return Err(SolveError::BadKernel {
                window: w,
                what: "pair_efficiency factor",
                value: p.factor,
            });
        }
        if update.k0_size_exponent != self.scheme.size_exponent
            || update.collision_exponent != self.scheme.collision_exponent
            || update.pair_efficiency != self.scheme.pair_factors
        {
            // the pair table with this window's size law and collision
            // power (a pure function of the update, so a resumed or
            // replayed run builds the same)
            self.scheme = Scheme::with_kernel(
                self.config.method,
                self.scheme.grid.clone(),
                self.scheme.shape,
                update.k0_size_exponent,
                update.collision_exponent,
                &update.pair_efficiency,
            )?;
        }
        let rate = Rate {
            k0: update.k0,
            coefficient: if update.collision_scale_per_s > 0.0 {
                update.collision_scale_per_s
            } else {
                update.eta_per_s
            },
            bed_volume_m3: update.bed_volume_m3,
        };
        let stats = self.advance_to(update.t1_s, rate)?;
        Ok(self.snapshot(w, stats))
    }

    /// Volume carried off the grid so far, m³.
    pub fn volume_lost_m3(&self) -> f64 {
        self.y[self.scheme.cells()] * self.scheme.grid.v0_m3
    }

    /// Non-finite values, negative numbers beyond the integrator's absolute
    /// tolerance, and volume leaving the grid beyond the limit stop the run.
    fn check_state(&self) -> Result<(), SolveError> {
        for (k, &n) in self.numbers().iter().enumerate() {
            let what = if !n.is_finite() {
                "not finite"
            } else if n < -10.0 * self.config.tol.atol {
                "negative beyond tolerance"
            } else {
                continue;
            };
            return Err(SolveError::BadState {
                t_s: self.t_s,
                cell: k + 1,
                value: n,
                what,
            });
        }
        let lost = self.volume_lost_m3() / self.initial_volume_m3;
        if lost > self.config.max_lost_volume_fraction {
            return Err(SolveError::VolumeLost {
                t_s: self.t_s,
                percent: 100.0 * lost,
                cells: self.scheme.cells(),
                limit_percent: 100.0 * self.config.max_lost_volume_fraction,
            });
        }
        Ok(())
    }

    /// The distribution now.
    pub fn snapshot(&self, window: u32, solver: SolverStats) -> PsdSnapshot {
        let numbers = self.numbers().to_vec();
        let pivots_m3 = self.scheme.grid.pivots.clone();
        let moment = |p: i32| {
            numbers
                .iter()
                .zip(&pivots_m3)
                .map(|(n, x)| n * x.powi(p))
                .sum::<f64>()
        };
        PsdSnapshot {
            window,
            t_s: self.t_s,
            mu0: moment(0),
            mu1_m3: moment(1),
            mu2_m6: moment(2),
            volume_lost_m3: self.volume_lost_m3(),
            pivots_m3,
            numbers,
            solver,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use schemas::messages::Interval as Ci;

    fn update(window: u32, t0_s: f64, t1_s: f64, k0: f64) -> KernelUpdate {
        KernelUpdate {
            window,
            t0_s,
            t1_s,
            eta_per_s: 10.0,
            eta_ci95: Ci { lo: 9.0, hi: 11.0 },
            eta_batch_ci95: Ci { lo: 8.0, hi: 12.0 },
            surface: vec![],
            eta_ls_per_s: 10.0,
            eta_ls_rel_err: 0.0,
            collisions: 0,
            k0: K0Model::constant(k0),
            k0_ci95: Ci { lo: 0.0, hi: 1.0 },
            aggregations: 0,
            bed_volume_m3: 1e-5,
            eta_sliding_per_s: 10.0,
            eta_sliding_ci95: Ci { lo: 9.0, hi: 11.0 },
            eta_sliding_ls_per_s: 10.0,
            eta_sliding_ls_rel_err: 0.0,
            k0_window: k0,
            k0_window_ci95: Ci { lo: 0.0, hi: 1.0 },
            k0_feed: schemas::messages::K0Feed::Cumulative,
            rate_fits: vec![],
            rate_fit_chosen: 0,
            extrapolated: false,
            k0_size_exponent: 0.0,
            collision_exponent: schemas::messages::SHEAR_POWER,
            collision_scale_per_s: 0.0,
            pair_efficiency: Vec::new(),
        }
    }

    fn config(method: Method, grid: GridChoice, cells: usize) -> SolverConfig {
        SolverConfig {
            method,
            grid,
            cells,
            ratio: 1.3,
            integrator: Integrator::Auto,
            tol: Tolerances {
                rtol: 1e-10,
                atol: 1e-10,
            },
            max_lost_volume_fraction: 1e-3,
        }
    }

    #[test]
    fn volume_is_kept_to_round_off_and_a_gap_is_an_error() {
        let init = [
            ClassCount {
                class: 1,
                count: 1000,
            },
            ClassCount {
                class: 3,
                count: 200,
            },
        ];
        for (m, g, n) in [
            (Method::ExactDiscrete, GridChoice::Uniform, 300),
            (Method::CellAverage, GridChoice::Geometric, 60),
            (Method::FixedPivot, GridChoice::Geometric, 60),
        ] {
            let mut s = PbeSolver::new(config(m, g, n), Shape::Shear, 1e-9, 0.0, &init).unwrap();
            let a = s.advance(&update(0, 0.0, 1.0, 0.0)).unwrap();
            assert_eq!(a.solver.rhs_evals, 0);
            let b = s.advance(&update(1, 1.0, 2.0, 0.2)).unwrap();
            assert!(b.mu0 < a.mu0 * 0.9, "{m:?}: {} vs {}", b.mu0, a.mu0);
            let v = b.mu1_m3 + b.volume_lost_m3;
            assert!(
                (v - a.mu1_m3).abs() < 1e-12 * a.mu1_m3,
                "{m:?}: {v} vs {}",
                a.mu1_m3
            );
            assert!(matches!(
                s.advance(&update(3, 3.0, 4.0, 1.0)),
                Err(SolveError::Gap { .. })
            ));
        }
    }

    /// Six 1 s windows of the shear kernel (η = 0.02 1/s, V0 = 1e-9 m³)
    /// from `init`: the last snapshot and the room the grid had left to grow.
    fn six_windows(config: SolverConfig, init: &[ClassCount]) -> (PsdSnapshot, usize) {
        let mut s = PbeSolver::new(config, Shape::Shear, 1e-9, 0.0, init).unwrap();
        let mut last = None;
        for k in 0..6u32 {
            let t = f64::from(k);
            last = Some(s.advance(&update(k, t, t + 1.0, 0.02)).unwrap());
        }
        (last.unwrap(), s.growth_room())
    }

    /// A uniform grid far too short for the run (8 cells where the run
    /// reaches past class 30) grows, and ends where a run on a long grid
    /// from the start ends: the same numbers to the integrator's
    /// tolerance, volume kept, and the label names the cells in use.
    #[test]
    fn a_short_uniform_grid_grows_and_matches_a_long_one() {
        let init = [ClassCount {
            class: 1,
            count: 2000,
        }];
        let run = |cells| {
            six_windows(
                config(Method::ExactDiscrete, GridChoice::Uniform, cells),
                &init,
            )
            .0
        };
        let (short, long) = (run(8), run(256));
        assert!(
            short.solver.method.contains("x128"),
            "{}",
            short.solver.method
        );
        assert!(
            long.solver.method.contains("x256"),
            "{}",
            long.solver.method
        );
        // the long grid loses nothing measurable; the grown one at most
        // GROW_AT_LOST_FRACTION per interval
        assert!(
            long.volume_lost_m3 < 1e-12 * long.mu1_m3,
            "{}",
            long.volume_lost_m3
        );
        assert!(short.volume_lost_m3 < 6.0 * GROW_AT_LOST_FRACTION * short.mu1_m3);
        for (k, (a, b)) in short.numbers.iter().zip(&long.numbers).enumerate() {
            assert!(
                (a - b).abs() < 1e-5 * b.max(1.0),
                "class {}: grown {a} against long {b}",
                k + 1
            );
        }
        assert!((short.mu0 - long.mu0).abs() < 1e-6 * long.mu0);
    }

    /// A grid that must grow more than once inside one interval (2 cells
    /// where the window reaches past class 30) grows each time from the
    /// interval's start on the grid it has (before, the second growth read
    /// the first's state and indexed past it: a panic), and ends where a
    /// long grid ends.
    #[test]
    fn a_grid_grows_several_times_in_one_interval() {
        let init = [ClassCount {
            class: 1,
            count: 2000,
        }];
        let run = |cells| {
            let c = config(Method::ExactDiscrete, GridChoice::Uniform, cells);
            let mut s = PbeSolver::new(c, Shape::Shear, 1e-9, 0.0, &init).unwrap();
            s.advance(&update(0, 0.0, 1.0, 0.12)).unwrap()
        };
        let (short, long) = (run(2), run(256));
        assert!(
            !short.solver.method.contains("x2/") && !short.solver.method.contains("x4/"),
            "grew once at most: {}",
            short.solver.method
        );
        for (k, (a, b)) in short.numbers.iter().zip(&long.numbers).enumerate() {
            assert!(
                (a - b).abs() < 1e-5 * b.max(1.0),
                "class {}: grown {a} against long {b}",
                k + 1
            );
        }
        assert!((short.mu0 - long.mu0).abs() < 1e-6 * long.mu0);
    }

    /// A geometric grid too short for the run (12 cells of ratio 1.3 span
    /// ~18 V0; the run reaches past ~100 V0) grows for both methods, ends
    /// where a run on a long grid ends, keeps the volume it would have
    /// kept, and stops growing where the grid holds all the volume merged.
    #[test]
    fn a_short_geometric_grid_grows_and_matches_a_long_one() {
        let init = [ClassCount {
            class: 1,
            count: 2000,
        }];
        for method in [Method::CellAverage, Method::FixedPivot] {
            let run = |cells| six_windows(config(method, GridChoice::Geometric, cells), &init);
            let ((short, room), (long, _)) = (run(12), run(40));
            assert!(
                short.solver.method.contains("x24"),
                "{}",
                short.solver.method
            );
            // 2000 V0 in all: ln 2000 / ln 1.3 = 28.97, so 30 cells at most
            assert_eq!(room, 30);
            for (k, (a, b)) in short.numbers.iter().zip(&long.numbers).enumerate() {
                assert!(
                    (a - b).abs() < 1e-5 * b.max(1.0),
                    "{method:?} cell {k}: grown {a} against long {b}"
                );
            }
            assert!((short.mu1_m3 - long.mu1_m3).abs() < 1e-6 * long.mu1_m3);
            assert!(short.volume_lost_m3 < 6.0 * GROW_AT_LOST_FRACTION * short.mu1_m3);
        }
    }

    #[test]
    fn a_bad_kernel_or_state_is_reported_with_time_and_cell() {
        let init = [ClassCount {
            class: 1,
            count: 100,
        }];
        let c = config(Method::ExactDiscrete, GridChoice::Uniform, 20);
        let mut s = PbeSolver::new(c.clone(), Shape::Shear, 1e-9, 0.0, &init).unwrap();
        let mut u = update(0, 0.0, 1.0, 1.0);
        u.eta_per_s = f64::NAN;
        assert!(matches!(
            s.advance(&u),
            Err(SolveError::BadKernel {
                window: 0,
                what: "eta_per_s",
                ..
            })
        ));
        // a negative number beyond tolerance, and a non-finite one, in cell 4
        for (bad, what) in [
            (-1.0, "negative beyond tolerance"),
            (f64::INFINITY, "not finite"),
        ] {
            let mut n = vec![10.0; 20];
            n[3] = bad;
            let mut s = PbeSolver::from_numbers(c.clone(), Shape::Shear, 1e-9, 2.0, &n).unwrap();
            let e = s.advance(&update(0, 2.0, 3.0, 0.0)).unwrap_err();
            assert_eq!(
                e,
                SolveError::BadState {
                    t_s: 3.0,
                    cell: 4,
                    value: bad,
                    what
                },
                "{e}"
            );
            assert!(e.to_string().contains("t = 3 s, cell 4"), "{e}");
        }
    }

    #[test]
    fn a_grid_too_short_for_the_start_is_named() {
        let init = [ClassCount { class: 9, count: 1 }];
        let e = PbeSolver::new(
            config(Method::ExactDiscrete, GridChoice::Uniform, 8),
            Shape::Shear,
            1e-9,
            0.0,
            &init,
        )
        .err()
        .unwrap();
        assert!(e.to_string().contains("macro.cells"), "{e}");
    }
}
