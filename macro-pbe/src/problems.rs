//! Test problems: a kernel and a start paired with the analytic solution
//! ([`crate::exact`]), shared by the tests and `macro-pbe bench`.
//!
//! Continuous problems start from the exponential n0(x) = (N0/x0) e^(−x/x0)
//! with N0 = x0 = 1 (per unit volume, V_bed = 1). A continuous density is
//! put on a grid with number and volume both kept ([`on_pivots`]): each
//! cell's ∫n and ∫x n (the first cell from 0, so nothing is lost below the
//! first edge) go to the pivots around the cell's mean volume by the lever
//! rule. The start is placed so, and so is the exact solution the numbers
//! are compared with. (Lumping ∫n at the pivot instead moved μ1(0) by +2.0,
//! +0.5 and +0.2 % on grids of ratio 2, √2 and ⁴√2, an error of the start
//! that then dominated the μ0 and μ2 errors reported for the methods.)

use std::time::Instant;

use schemas::messages::K0Model;

use crate::exact;
use crate::grid::Grid;
use crate::kernels::Shape;
use crate::solver::{PbeSolver, Rate, SolveError, SolverConfig};

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Problem {
    /// Constant kernel, discrete monodisperse start, N0 = 1000, β0 = 2e-3, t = 1 (τ = 2).
    ConstantDiscrete,
    /// Constant kernel β0 = 1, exponential start, t = 10 (τ = 10) (Scott).
    ConstantScott,
    /// Sum kernel β1 = 1, exponential start, t = 1.5 (T = 0.78) (Golovin).
    SumGolovin,
    /// Shear kernel η = 1, exponential start, t = 0.5; no closed form: the
    /// reference is a converged fine-grid run ([`reference_cells`]).
    Shear,
}

impl Problem {
    pub fn name(self) -> &'static str {
        match self {
            Problem::ConstantDiscrete => "constant-discrete",
            Problem::ConstantScott => "constant",
            Problem::SumGolovin => "sum",
            Problem::Shear => "shear",
        }
    }

    pub fn shape(self) -> Shape {
        match self {
            Problem::ConstantDiscrete | Problem::ConstantScott => Shape::Constant,
            Problem::SumGolovin => Shape::Sum,
            Problem::Shear => Shape::Shear,
        }
    }

    pub fn coefficient(self) -> f64 {
        match self {
            Problem::ConstantDiscrete => 2e-3,
            _ => 1.0,
        }
    }

    pub fn t_end(self) -> f64 {
        match self {
            Problem::ConstantDiscrete => 1.0,
            Problem::ConstantScott => 10.0,
            Problem::SumGolovin => 1.5,
            Problem::Shear => 0.5,
        }
    }

    /// Smallest pivot of the grids used for this problem.
    pub fn v0(self) -> f64 {
        match self {
            Problem::ConstantDiscrete => 1.0,
            _ => 1e-3,
        }
    }

    /// The largest volume a grid must reach for the solution at t_end
    /// (mass beyond it below ~1e-9).
    pub fn x_max(self) -> f64 {
        match self {
            Problem::ConstantDiscrete => 400.0,
            Problem::ConstantScott => 200.0,
            Problem::SumGolovin => 1e5,
            Problem::Shear => 1e5,
        }
    }

    /// Number of cells of a geometric grid with ratio `r` reaching x_max.
    pub fn cells_for_ratio(self, r: f64) -> usize {
        self.cells_to(r, self.x_max())
    }

    pub fn rate(self) -> Rate {
        Rate {
            k0: K0Model::constant(1.0),
            coefficient: self.coefficient(),
            bed_volume_m3: 1.0,
        }
    }

    /// Initial cell numbers on `grid`.
    pub fn initial(self, grid: &Grid) -> Vec<f64> {
        match self {
            Problem::ConstantDiscrete => {
                let mut n = vec![0.0; grid.cells()];
                n[0] = 1000.0;
                n
            }
            _ => on_pivots(grid, |x| exact::exponential(x, 1.0, 1.0)),
        }
    }

    /// Exact numbers at t_end on the grid's pivots ([`on_pivots`]), where
    /// there is a closed form.
    pub fn exact_cells(self, grid: &Grid) -> Option<Vec<f64>> {
        self.exact_at(grid, self.t_end())
    }

    /// Exact numbers at `t` on the grid's pivots, where there is a closed form.
    pub fn exact_at(self, grid: &Grid, t: f64) -> Option<Vec<f64>> {
        match self {
            Problem::ConstantDiscrete => Some(
                (1..=grid.cells() as u32)
                    .map(|k| exact::constant_discrete(k, 1000.0, 2e-3, t))
                    .collect(),
            ),
            Problem::ConstantScott => Some(on_pivots(grid, |x| {
                exact::constant_scott(x, 1.0, 1.0, 1.0, t)
            })),
            Problem::SumGolovin => Some(on_pivots(grid, |x| {
                exact::sum_golovin(x.max(1e-300), 1.0, 1.0, 1.0, t)
            })),
            Problem::Shear => None,
        }
    }

    /// The exact moments μ0, μ1, μ2 of the continuous solution at `t`,
    /// where known: constant kernel (τ = t) μ0 = 2/(τ + 2), μ1 = 1,
    /// μ2 = τ + 2; sum kernel μ0 = e^(−t), μ1 = 1, μ2 = 2 e^(2t)
    /// (dμ2/dt = 2 β1 μ1 μ2).
    pub fn exact_moments(self, t: f64) -> Option<[f64; 3]> {
        match self {
            Problem::ConstantScott => Some([2.0 / (t + 2.0), 1.0, t + 2.0]),
            Problem::SumGolovin => Some([(-t).exp(), 1.0, 2.0 * (2.0 * t).exp()]),
            Problem::ConstantDiscrete | Problem::Shear => None,
        }
    }

    /// The bench's two times: about 50 % and 95 % of the particles
    /// aggregated (μ0 at 0.5 and 0.05 of μ0(0)): constant kernel t = 2, 38;
    /// sum kernel ln 2, ln 20; shear 0.219 and 1.409, read off a converged
    /// run (cell average, r = ⁴√2, rtol 1e-8: μ0 = 0.4991 and 0.0499).
    pub fn bench_times(self) -> [f64; 2] {
        match self {
            Problem::ConstantDiscrete => [0.5, 1.0],
            Problem::ConstantScott => [2.0, 38.0],
            Problem::SumGolovin => [2f64.ln(), 20f64.ln()],
            Problem::Shear => [0.219, 1.409],
        }
    }

    /// The largest volume a grid must reach for the solution at the
    /// bench's later time (the volume beyond it ≲ 1e-12: constant kernel
    /// e^(−x/20), sum kernel e^(−6.4e-4 x) at t = ln 20).
    pub fn bench_x_max(self) -> f64 {
        match self {
            Problem::ConstantDiscrete => 400.0,
            Problem::ConstantScott => 1e3,
            Problem::SumGolovin => 1e5,
            Problem::Shear => 1e6,
        }
    }

    /// Cells of a geometric grid with ratio `r` from v0 to `x_max`.
    pub fn cells_to(self, r: f64, x_max: f64) -> usize {
        ((x_max / self.v0()).ln() / r.ln()).ceil() as usize + 1
    }
}

/// The density `f` on the pivots of `grid`, number and volume kept.
pub fn on_pivots(grid: &Grid, f: impl Fn(f64) -> f64) -> Vec<f64> {
    let numbers = cell_integrals(grid, &f);
    let volumes = cell_integrals(grid, |x| x * f(x));
    crate::cell_average::onto_pivots(grid, &numbers, &volumes)
}

/// ∫ f over each cell of `grid` (the first from 0).
pub fn cell_integrals(grid: &Grid, f: impl Fn(f64) -> f64) -> Vec<f64> {
    (0..grid.cells())
        .map(|i| {
            let a = if i == 0 { 0.0 } else { grid.edges[i] };
            exact::integrate(&f, a, grid.edges[i + 1], 16)
        })
        .collect()
}

/// Σ |N_i − E_i| / Σ E_i.
pub fn relative_l1(numbers: &[f64], exact: &[f64]) -> f64 {
    let num: f64 = numbers.iter().zip(exact).map(|(a, b)| (a - b).abs()).sum();
    num / exact.iter().sum::<f64>()
}

/// One run of a problem: the numbers at t_end and what they cost.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub grid: Grid,
    pub numbers: Vec<f64>,
    pub wall_s: f64,
    pub steps: u64,
    pub rhs_evals: u64,
    pub integrator: String,
    /// Volume carried off the grid so far, m³.
    pub volume_lost_m3: f64,
}

/// Solves `problem` with `config` (whose grid is built with v0 = problem.v0()).
pub fn solve(problem: Problem, config: SolverConfig) -> Result<Outcome, SolveError> {
    let mut at = solve_at(problem, config, &[problem.t_end()])?;
    Ok(at.remove(0))
}

/// Solves `problem` with `config` through each of `times` (ascending),
/// with its numbers and cost from the start at each.
pub fn solve_at(
    problem: Problem,
    config: SolverConfig,
    times: &[f64],
) -> Result<Vec<Outcome>, SolveError> {
    let grid = config.grid(problem.v0())?;
    let initial = problem.initial(&grid);
    let started = Instant::now();
    let mut s = PbeSolver::from_numbers(config, problem.shape(), problem.v0(), 0.0, &initial)?;
    let (mut steps, mut rhs_evals) = (0, 0);
    times
        .iter()
        .map(|&t| {
            let stats = s.advance_to(t, problem.rate())?;
            steps += stats.steps;
            rhs_evals += stats.rhs_evals;
            Ok(Outcome {
                wall_s: started.elapsed().as_secs_f64(),
                numbers: s.numbers().to_vec(),
                grid: s.grid().clone(),
                steps,
                rhs_evals,
                integrator: stats.method,
                volume_lost_m3: s.volume_lost_m3(),
            })
        })
        .collect()
}

/// A converged reference for problems without a closed form: a run on a
/// geometric grid of ratio 2^(1/16) reaching `x_max` with the cell-average
/// method at rtol 1e-10 (Tsit45), its numbers at each of `times`.
pub fn reference(problem: Problem, times: &[f64], x_max: f64) -> Result<Vec<Outcome>, SolveError> {
    let ratio = 2f64.powf(1.0 / 16.0);
    let config = SolverConfig {
        method: crate::scheme::Method::CellAverage,
        grid: schemas::scene::GridChoice::Geometric,
        cells: problem.cells_to(ratio, x_max),
        ratio,
        integrator: crate::integrate::Integrator::Tsit45,
        tol: crate::integrate::Tolerances {
            rtol: 1e-10,
            atol: 1e-13,
        },
        max_lost_volume_fraction: 1e-3,
    };
    solve_at(problem, config, times)
}

/// The reference's numbers on the pivots of `grid`, number and volume
/// kept: each fine cell's number is spread uniformly over its volume
/// interval and shared among the coarse cells it overlaps, each share
/// carrying the volume of its piece of the interval (scaled so that the
/// shares' volumes add up to the fine cell's n x); the coarse cells'
/// numbers and volumes are then placed on the pivots as [`on_pivots`]
/// places a density. (Giving each fine pivot whole to the coarse cell that
/// holds it moved content across every coarse edge the fine edges do not
/// meet: 6 % of L1 at the start on a ∛2 grid against the 2^(1/16) reference.)
pub fn on_grid(reference: &Outcome, grid: &Grid) -> Vec<f64> {
    let (mut numbers, mut volumes) = (vec![0.0; grid.cells()], vec![0.0; grid.cells()]);
    let fine = &reference.grid;
    for (i, &n) in reference.numbers.iter().enumerate() {
        let (a, b) = (if i == 0 { 0.0 } else { fine.edges[i] }, fine.edges[i + 1]);
        let scale = fine.pivots[i] / (0.5 * (a + b));
        for c in 0..grid.cells() {
            let lo_edge = if c == 0 { 0.0 } else { grid.edges[c] };
            let (lo, hi) = (a.max(lo_edge), b.min(grid.edges[c + 1]));
            if hi > lo {
                let share = n * (hi - lo) / (b - a);
                numbers[c] += share;
                volumes[c] += share * 0.5 * (lo + hi) * scale;
            }
        }
    }
    crate::cell_average::onto_pivots(grid, &numbers, &volumes)
}
