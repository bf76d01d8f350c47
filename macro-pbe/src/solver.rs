//! Advances the size distribution over each kernel update's interval.

use std::time::Instant;

use ode_solvers::dop_shared::{IntegrationError, OutputType};
use ode_solvers::{DVector, Dopri5, System};
use schemas::messages::{ClassCount, KernelUpdate, PsdSnapshot, SolverStats};
use thiserror::Error;

use crate::discrete::DiscreteRhs;
use crate::kernel::{ShearKernel, shear_shape};

/// Name of the method in snapshots.
pub const METHOD: &str = "exact-discrete/dopri5";

#[derive(Debug, Error, PartialEq)]
pub enum SolveError {
    #[error(
        "class {class} of the initial distribution is past the grid's {classes} classes; raise `macro.max_class`"
    )]
    GridTooShort { class: u32, classes: usize },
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
    #[error("integration over window {window} [{t0_s}, {t1_s}) s failed: {detail}")]
    Integration {
        window: u32,
        t0_s: f64,
        t1_s: f64,
        detail: String,
    },
    #[error("at t = {t_s} s, class {class}: N = {value} ({what})")]
    BadState {
        t_s: f64,
        class: usize,
        value: f64,
        what: &'static str,
    },
}

/// Tolerances of the integrator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerances {
    pub rtol: f64,
    pub atol: f64,
}

/// The macro solver's state.
pub struct PbeSolver {
    rhs: DiscreteRhs,
    v0_m3: f64,
    tol: Tolerances,
    t_s: f64,
    /// N_1..N_C then the lost volume in units of V0.
    y: Vec<f64>,
}

struct Interval<'a> {
    rhs: &'a DiscreteRhs,
    kernel: ShearKernel,
}

impl System<f64, DVector<f64>> for Interval<'_> {
    fn system(&self, t: f64, y: &DVector<f64>, dy: &mut DVector<f64>) {
        self.rhs
            .eval(self.kernel.scale(t), y.as_slice(), dy.as_mut_slice());
    }
}

impl PbeSolver {
    /// A solver on classes 1..=classes, starting at `t0_s` from `initial`.
    pub fn new(
        classes: usize,
        v0_m3: f64,
        tol: Tolerances,
        t0_s: f64,
        initial: &[ClassCount],
    ) -> Result<Self, SolveError> {
        let rhs = DiscreteRhs::new(classes, shear_shape);
        let mut y = vec![0.0; rhs.state_len()];
        for c in initial {
            if c.class == 0 || c.class as usize > classes {
                return Err(SolveError::GridTooShort {
                    class: c.class,
                    classes,
                });
            }
            y[c.class as usize - 1] = c.count as f64;
        }
        Ok(PbeSolver {
            rhs,
            v0_m3,
            tol,
            t_s: t0_s,
            y,
        })
    }

    pub fn time_s(&self) -> f64 {
        self.t_s
    }

    pub fn numbers(&self) -> &[f64] {
        &self.y[..self.rhs.classes()]
    }

    /// Integrates over the update's interval [t0, t1) with its kernel and
    /// returns the snapshot at t1.
    pub fn advance(&mut self, update: &KernelUpdate) -> Result<PsdSnapshot, SolveError> {
        let started = Instant::now();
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
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(SolveError::BadKernel {
                    window: w,
                    what,
                    value,
                });
            }
        }
        let kernel = ShearKernel::from_update(update, self.v0_m3);
        let (t0, t1) = (self.t_s, update.t1_s);
        let mut stats = SolverStats {
            method: METHOD.to_owned(),
            steps: 0,
            rejected_steps: 0,
            rhs_evals: 0,
            wall_s: 0.0,
        };
        if kernel.scale(t0) != 0.0 || kernel.scale(t1) != 0.0 {
            let system = Interval {
                rhs: &self.rhs,
                kernel,
            };
            let y0 = DVector::from_column_slice(&self.y);
            let mut stepper =
                Dopri5::new(system, t0, t1, t1 - t0, y0, self.tol.rtol, self.tol.atol);
            // ode_solvers 0.6.2's Dense output returns a wrong end point
            // (y' = −y over [1, 2]: 0.3749 instead of e⁻¹ at rtol 1e-10);
            // Sparse output ends exactly on the last accepted step at t1.
            stepper.set_output(OutputType::Sparse);
            let st =
                stepper
                    .integrate()
                    .map_err(|e: IntegrationError| SolveError::Integration {
                        window: w,
                        t0_s: t0,
                        t1_s: t1,
                        detail: e.to_string(),
                    })?;
            let last = stepper
                .y_out()
                .last()
                .ok_or_else(|| SolveError::Integration {
                    window: w,
                    t0_s: t0,
                    t1_s: t1,
                    detail: "no output".into(),
                })?;
            self.y.copy_from_slice(last.as_slice());
            stats.steps = st.accepted_steps as u64;
            stats.rejected_steps = st.rejected_steps as u64;
            stats.rhs_evals = st.num_eval as u64;
        }
        self.t_s = t1;
        self.check_state()?;
        stats.wall_s = started.elapsed().as_secs_f64();
        Ok(self.snapshot(w, stats))
    }

    /// Non-finite values, or negative numbers beyond the integrator's
    /// absolute tolerance, stop the run.
    fn check_state(&self) -> Result<(), SolveError> {
        for (k, &n) in self.numbers().iter().enumerate() {
            let what = if !n.is_finite() {
                "not finite"
            } else if n < -10.0 * self.tol.atol {
                "negative beyond tolerance"
            } else {
                continue;
            };
            return Err(SolveError::BadState {
                t_s: self.t_s,
                class: k + 1,
                value: n,
                what,
            });
        }
        Ok(())
    }

    /// The distribution now.
    pub fn snapshot(&self, window: u32, solver: SolverStats) -> PsdSnapshot {
        let v0 = self.v0_m3;
        let numbers = self.numbers().to_vec();
        let pivots_m3: Vec<f64> = (1..=numbers.len()).map(|k| k as f64 * v0).collect();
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
            volume_lost_m3: self.y[self.rhs.classes()] * v0,
            pivots_m3,
            numbers,
            solver,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use schemas::messages::{Interval as Ci, K0Model};

    fn update(window: u32, t0_s: f64, t1_s: f64, k0: f64) -> KernelUpdate {
        KernelUpdate {
            window,
            t0_s,
            t1_s,
            eta_per_s: 10.0,
            eta_ci95: Ci { lo: 9.0, hi: 11.0 },
            eta_ls_per_s: 10.0,
            eta_ls_rel_err: 0.0,
            collisions: 0,
            k0: K0Model::constant(k0),
            k0_ci95: Ci { lo: 0.0, hi: 1.0 },
            aggregations: 0,
            bed_volume_m3: 1e-5,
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
        let tol = Tolerances {
            rtol: 1e-10,
            atol: 1e-10,
        };
        let mut s = PbeSolver::new(200, 1e-9, tol, 0.0, &init).unwrap();
        let a = s.advance(&update(0, 0.0, 1.0, 0.0)).unwrap();
        assert_eq!(a.solver.rhs_evals, 0);
        let b = s.advance(&update(1, 1.0, 2.0, 1.0)).unwrap();
        assert!(b.mu0 < a.mu0 * 0.9, "{} vs {}", b.mu0, a.mu0);
        let v = b.mu1_m3 + b.volume_lost_m3;
        assert!(
            (v - a.mu1_m3).abs() < 1e-12 * a.mu1_m3,
            "{v} vs {}",
            a.mu1_m3
        );
        assert!(matches!(
            s.advance(&update(3, 3.0, 4.0, 1.0)),
            Err(SolveError::Gap { .. })
        ));
    }

    #[test]
    fn a_grid_too_short_for_the_start_is_named() {
        let init = [ClassCount { class: 9, count: 1 }];
        let tol = Tolerances {
            rtol: 1e-6,
            atol: 1e-6,
        };
        let e = PbeSolver::new(8, 1e-9, tol, 0.0, &init).err().unwrap();
        assert!(e.to_string().contains("macro.max_class"), "{e}");
    }
}
