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
        ((self.x_max() / self.v0()).ln() / r.ln()).ceil() as usize + 1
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
        let t = self.t_end();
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
}

/// Solves `problem` with `config` (whose grid is built with v0 = problem.v0()).
pub fn solve(problem: Problem, config: SolverConfig) -> Result<Outcome, SolveError> {
    let grid = config.grid(problem.v0())?;
    let initial = problem.initial(&grid);
    let started = Instant::now();
    let mut s = PbeSolver::from_numbers(config, problem.shape(), problem.v0(), 0.0, &initial)?;
    let stats = s.advance_to(problem.t_end(), problem.rate())?;
    Ok(Outcome {
        wall_s: started.elapsed().as_secs_f64(),
        numbers: s.numbers().to_vec(),
        grid: s.grid().clone(),
        steps: stats.steps,
        rhs_evals: stats.rhs_evals,
        integrator: stats.method,
    })
}

/// A converged reference for problems without a closed form: a run on a
/// geometric grid of ratio 2^(1/16) with the cell-average method at
/// rtol 1e-10 (Tsit45).
pub fn reference(problem: Problem) -> Result<Outcome, SolveError> {
    let ratio = 2f64.powf(1.0 / 16.0);
    let config = SolverConfig {
        method: crate::scheme::Method::CellAverage,
        grid: schemas::scene::GridChoice::Geometric,
        cells: problem.cells_for_ratio(ratio),
        ratio,
        integrator: crate::integrate::Integrator::Tsit45,
        tol: crate::integrate::Tolerances {
            rtol: 1e-10,
            atol: 1e-13,
        },
        max_lost_volume_fraction: 1e-3,
    };
    solve(problem, config)
}

/// The reference's numbers on the pivots of `grid`: each fine pivot's
/// number and volume are summed into the coarse cell that holds it and
/// placed on the coarse pivots as [`on_pivots`] places a density.
pub fn on_grid(reference: &Outcome, grid: &Grid) -> Vec<f64> {
    let (mut numbers, mut volumes) = (vec![0.0; grid.cells()], vec![0.0; grid.cells()]);
    let fine = &reference.grid;
    for (&n, &x) in reference.numbers.iter().zip(&fine.pivots) {
        if let Some(c) = grid.cell_of(x) {
            numbers[c] += n;
            volumes[c] += n * x;
        }
    }
    crate::cell_average::onto_pivots(grid, &numbers, &volumes)
}
