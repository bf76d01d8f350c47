//! Time integration of a scheme over one interval, with diffsol.
//!
//! Why diffsol (0.19, nalgebra backend): one well-kept crate gives both an
//! adaptive explicit method (Tsitouras 5(4), `tsit45`) and implicit ones
//! (BDF, with the Jacobian formed from the Jacobian-vector product we give),
//! behind one stepping API with step statistics, and it stops exactly at a
//! requested time. ode_solvers (first used here) has Dopri5 but no implicit
//! method, and its 0.6.2 dense output returned a wrong end point.
//!
//! The Jacobian-vector product is exact ([`Scheme::jvp`]): the right-hand
//! side is quadratic in the cell numbers (cell average's placement
//! piecewise linear), so J·v costs one pass over the pair table (two for
//! cell average), where a forward difference cost two right-hand sides and
//! lost half the digits. `rhs_evals` counts passes over the pair table.

use std::cell::{Cell, RefCell};

use crate::scheme::Scheme;
use diffsol::{NalgebraLU, NalgebraMat, OdeBuilder, OdeSolverMethod, OdeSolverStopReason, Vector};

pub use schemas::scene::IntegratorChoice as Integrator;

/// Auto picks BDF when Δt · max_i |∂ḟ_i/∂N_i| exceeds this: an explicit
/// method's stability limit (|hλ| ≲ 3.5 for Tsit45) would then need over
/// ~30 steps however loose the tolerance, each step costing 7 right-hand
/// sides, while BDF needs a few steps and a Jacobian.
pub const STIFF: f64 = 100.0;

/// An explicit run gives up after this many steps (and says the problem is stiff).
pub const MAX_STEPS: usize = 200_000;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerances {
    pub rtol: f64,
    pub atol: f64,
}

/// What one interval cost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Steps {
    /// The integrator actually used.
    pub integrator: Integrator,
    pub steps: u64,
    pub rejected: u64,
    pub rhs_evals: u64,
    /// Where the integration stopped before t1 because the volume off the
    /// grid reached the [`integrate`] call's `stop_lost_v0` (the state is
    /// then the solution at that time).
    pub stopped_at_s: Option<f64>,
}

/// The stiffness measure Δt · max_i d_i over the *occupied* cells
/// (N_i > atol), d_i = Σ_k β_ik N_k the loss-rate coefficient of cell i. Empty
/// cells are left out: their fast modes start at zero and stay there until
/// something is born into them, so they do not hold an explicit step back.
pub fn stiffness(scheme: &Scheme, scale: f64, y: &[f64], dt: f64, atol: f64) -> f64 {
    dt * scheme
        .loss_rates(scale, y)
        .into_iter()
        .zip(y)
        .filter(|(_, n)| n.abs() > atol)
        .map(|(d, _)| d)
        .fold(0.0, f64::max)
}

/// Integrates y' = f(t, y) of `scheme` with β = scale(t) · shape over `span` (t0..t1),
/// overwriting `y`.
///
/// With `stop_lost_v0`, the integration stops where the volume carried
/// off the grid (the state's last component, in V0) reaches that value: a
/// root of the integrator (diffsol's event location), so the stop time
/// is found to the integrator's tolerance however long the interval, and
/// `y` is the solution there ([`Steps::stopped_at_s`]).
///
/// Auto starts with BDF when the interval is stiff at its start, else with
/// Tsit45; stiffness can also appear within the interval (a method that
/// spreads newborns into the grid's far, fast cells, as fixed pivot does),
/// so after 30, 300, 3000, … steps Tsit45's step h is held against the
/// Jacobian's spectral radius ρ ([`spectral_radius`]): h ρ above
/// [`STABILITY_BOUND`] means the step is held by stability, not accuracy,
/// and the interval is redone with BDF (the wasted work is counted). A
/// run that needs many small steps for accuracy alone (a tight tolerance)
/// stays explicit.
pub fn integrate(
    scheme: &Scheme,
    scale: &dyn Fn(f64) -> f64,
    y: &mut [f64],
    span: std::ops::Range<f64>,
    tol: Tolerances,
    integrator: Integrator,
    stop_lost_v0: Option<f64>,
) -> Result<Steps, String> {
    let (t0, t1) = (span.start, span.end);
    let y0 = y.to_vec();
    let stop = stop_lost_v0.unwrap_or(f64::INFINITY);
    let go = |which: Integrator, auto: bool, y: &mut [f64]| {
        run(scheme, scale, &y0, y, t0, t1, tol, which, auto, stop)
    };
    match integrator {
        Integrator::Auto => {
            let s = scale(t0).abs().max(scale(t1).abs());
            if stiffness(scheme, s, y, t1 - t0, tol.atol) > STIFF {
                return go(Integrator::Bdf, false, y).map_err(|e| e.0);
            }
            match go(Integrator::Tsit45, true, y) {
                Ok(steps) => Ok(steps),
                Err(Failure(_, true, wasted)) => {
                    let mut steps = go(Integrator::Bdf, false, y).map_err(|e| e.0)?;
                    steps.rhs_evals += wasted;
                    Ok(steps)
                }
                Err(e) => Err(e.0),
            }
        }
        chosen => go(chosen, false, y).map_err(|e| e.0),
    }
}

/// Auto's explicit step is held by stability when h ρ exceeds this: Tsit45's
/// stability region reaches |hλ| ≈ 3.3 on the negative real axis, and an
/// accuracy-limited step sits well inside it.
pub const STABILITY_BOUND: f64 = 2.0;

/// The spectral radius of the Jacobian at `y` (β = scale · shape), by 15
/// power iterations with the exact J·v from a fixed start: the rate of
/// the fastest mode an explicit step must resolve. Returns it with the
/// passes over the pair table spent.
pub fn spectral_radius(scheme: &Scheme, scale: f64, y: &[f64]) -> (f64, u64) {
    const ITERATIONS: u64 = 15;
    let n = y.len();
    let mut v: Vec<f64> = (0..n).map(|i| 1.0 + 0.5 * (i as f64).sin()).collect();
    let mut w = vec![0.0; n];
    let mut work = vec![0.0; scheme.jvp_work_len()];
    let mut rho = 0.0;
    for _ in 0..ITERATIONS {
        let norm = v.iter().map(|a| a * a).sum::<f64>().sqrt();
        if norm == 0.0 {
            break;
        }
        v.iter_mut().for_each(|a| *a /= norm);
        scheme.jvp(scale, y, &v, &mut w, &mut work);
        rho = w.iter().map(|a| a * a).sum::<f64>().sqrt();
        std::mem::swap(&mut v, &mut w);
    }
    (rho, ITERATIONS * scheme.jvp_passes())
}

/// Why a run failed, whether it ran out of steps, and the RHS evaluations spent.
struct Failure(String, bool, u64);

#[allow(clippy::too_many_arguments)]
/// One integration with the integrator `chosen`; `auto` watches an
/// explicit run for stiffness.
fn run(
    scheme: &Scheme,
    scale: &dyn Fn(f64) -> f64,
    y0: &[f64],
    y: &mut [f64],
    t0: f64,
    t1: f64,
    tol: Tolerances,
    chosen: Integrator,
    auto: bool,
    stop_lost_v0: f64,
) -> Result<Steps, Failure> {
    let max_steps = MAX_STEPS;
    let n = scheme.state_len();
    // changes sign where the volume off the grid reaches the limit
    let root = |x: &[f64], _p: &[f64], _t: f64, out: &mut [f64]| {
        out[0] = stop_lost_v0 - x[n - 1];
    };
    let work = RefCell::new((
        vec![0.0; 2 * scheme.cells()],
        vec![0.0; scheme.jvp_work_len()],
    ));
    let evals = Cell::new(0u64);
    let f = |x: &[f64], _p: &[f64], t: f64, out: &mut [f64]| {
        evals.set(evals.get() + 1);
        scheme.eval(scale(t), x, out, &mut work.borrow_mut().0);
    };
    let jvp = |x: &[f64], _p: &[f64], t: f64, v: &[f64], out: &mut [f64]| {
        evals.set(evals.get() + scheme.jvp_passes());
        scheme.jvp(scale(t), x, v, out, &mut work.borrow_mut().1);
    };
    // auto's explicit run: whether its step h at (t, y) is held by stability
    let held_by_stability = |y: &[f64], t: f64, h: f64| {
        let (rho, passes) = spectral_radius(scheme, scale(t), y);
        evals.set(evals.get() + passes);
        h.abs() * rho > STABILITY_BOUND
    };
    let check: Option<&StiffTest> = auto.then_some(&held_by_stability);
    let fail = |e: String, out_of_steps: bool| Failure(e, out_of_steps, evals.get());
    let mut problem = OdeBuilder::<NalgebraMat<f64>>::new()
        .t0(t0)
        .rtol(tol.rtol)
        .atol([tol.atol])
        .rhs_implicit(f, jvp)
        .root(root, 1)
        .init(
            |_p: &[f64], _t: f64, out: &mut [f64]| out.copy_from_slice(y0),
            n,
        )
        .build()
        .map_err(|e| fail(e.to_string(), false))?;
    problem.ode_options.max_number_timesteps = max_steps;
    let (stats, stopped_at_s) = match chosen {
        Integrator::Tsit45 => {
            let mut s = problem.tsit45().map_err(|e| fail(e.to_string(), false))?;
            let stopped =
                run_to(&mut s, t1, max_steps, y, check).map_err(|(e, out)| fail(e, out))?;
            (s.get_statistics().clone(), stopped)
        }
        _ => {
            let mut s = problem
                .bdf::<NalgebraLU<f64>>()
                .map_err(|e| fail(e.to_string(), false))?;
            let stopped =
                run_to(&mut s, t1, max_steps, y, check).map_err(|(e, out)| fail(e, out))?;
            (s.get_statistics().clone(), stopped)
        }
    };
    Ok(Steps {
        integrator: chosen,
        steps: stats.number_of_steps as u64,
        rejected: stats.number_of_error_test_failures as u64,
        rhs_evals: evals.get(),
        stopped_at_s,
    })
}

static INTERRUPT: std::sync::OnceLock<std::sync::Arc<std::sync::atomic::AtomicBool>> =
    std::sync::OnceLock::new();

/// Makes every integration in this process stop at its next step once
/// `flag` is set (the process's Ctrl-C flag), so that a long solve is
/// interrupted within one step, not at its end. Set once; later calls are
/// ignored.
pub fn interrupt_on(flag: std::sync::Arc<std::sync::atomic::AtomicBool>) {
    let _ = INTERRUPT.set(flag);
}

/// The message of an integration stopped by [`interrupt_on`]'s flag.
pub const INTERRUPTED: &str = "interrupted (Ctrl-C)";

fn interrupted() -> bool {
    INTERRUPT
        .get()
        .is_some_and(|f| f.load(std::sync::atomic::Ordering::Relaxed))
}

/// Whether an explicit step h at (y, t) is held by stability: (y, t, h).
type StiffTest<'a> = dyn Fn(&[f64], f64, f64) -> bool + 'a;

/// Steps `s` to `t1` (or to its root) and writes the state there into
/// `y`; returns the root's time if it stopped there. With `stiff`, after
/// 30, 300, 3000, … steps the run gives up (as if out of steps) when
/// `stiff(y, t, h)` says its step is held by stability.
fn run_to<'a, Eqn, S>(
    s: &mut S,
    t1: f64,
    max_steps: usize,
    y: &mut [f64],
    stiff: Option<&StiffTest>,
) -> Result<Option<f64>, (String, bool)>
where
    Eqn: diffsol::OdeEquations<T = f64> + 'a,
    Eqn::V: Vector<T = f64>,
    S: OdeSolverMethod<'a, Eqn>,
{
    s.set_stop_time(t1).map_err(|e| (e.to_string(), false))?;
    let mut next_check = 30;
    loop {
        if interrupted() {
            return Err((format!("{INTERRUPTED} at t = {}", s.state().t), false));
        }
        if let Some(stiff) = stiff {
            let steps = s.get_statistics().number_of_steps;
            if steps >= next_check {
                next_check *= 10;
                let state = s.state();
                if stiff(&state.y.clone_as_vec(), state.t, state.h) {
                    let msg = format!("stiff at t = {} after {steps} explicit steps", state.t);
                    return Err((msg, true));
                }
            }
        }
        match s.step() {
            Ok(OdeSolverStopReason::TstopReached) => {
                y.copy_from_slice(&s.state().y.clone_as_vec());
                return Ok(None);
            }
            Ok(OdeSolverStopReason::RootFound(t_root, _)) => {
                let at = s
                    .interpolate(t_root)
                    .map_err(|e| (format!("{e} at t = {t_root}"), false))?;
                y.copy_from_slice(&at.clone_as_vec());
                return Ok(Some(t_root));
            }
            Ok(_) => {}
            Err(e) => {
                let steps = s.get_statistics().number_of_steps;
                return Err(if steps >= max_steps {
                    let msg = format!(
                        "{e} after {steps} steps at t = {}: the problem is stiff for an explicit method; use integrator = \"bdf\" or \"auto\"",
                        s.state().t
                    );
                    (msg, true)
                } else {
                    (format!("{e} at t = {}", s.state().t), false)
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Grid;
    use crate::kernels::Shape;
    use crate::scheme::Method;

    /// Monodisperse N0 under the constant kernel β: J's eigenvalues are
    /// −2βN0 (the monomers) and −βN0 (every other class, swept by the
    /// monomers). J is not normal, so 15 power iterations give an
    /// estimate, within 5 % here: the decision needs its order, not its
    /// digits.
    #[test]
    fn the_spectral_radius_is_the_fastest_rate() {
        let scheme = Scheme::new(
            Method::ExactDiscrete,
            Grid::uniform(20, 1.0).unwrap(),
            Shape::Constant,
        )
        .unwrap();
        let mut y = vec![0.0; 21];
        y[0] = 500.0;
        let (rho, passes) = spectral_radius(&scheme, 2e-3, &y);
        assert!((rho - 2.0 * 2e-3 * 500.0).abs() < 0.05 * rho, "ρ = {rho}");
        assert_eq!(passes, 15);
    }

    /// Stiffness the start rule cannot see: K0(t) ∝ t (10 − t), a quadratic
    /// fit that is zero at both ends of the interval, so the start rule
    /// (which looks at the rate at the ends) says not stiff, while in the
    /// middle small particles (V0) are swept up by large ones (2^40 V0,
    /// Brownian kernel) ~10^4 times faster than anything else happens.
    /// Auto starts explicit, sees h ρ above the bound at a check and
    /// finishes with BDF, for less than Tsit45 alone costs (it wastes the
    /// explicit steps taken before the check that sees the stiffness).
    #[test]
    fn auto_leaves_an_explicit_run_held_by_stability() {
        let scheme = Scheme::new(
            Method::CellAverage,
            Grid::geometric(56, 2.0, 1.0).unwrap(),
            Shape::Brownian,
        )
        .unwrap();
        let mut y0 = vec![0.0; 57];
        y0[0] = 1e3;
        y0[40] = 1e3;
        let tol = Tolerances {
            rtol: 1e-6,
            atol: 1e-9,
        };
        let scale = |t: f64| 5e-5 * t * (10.0 - t) / 25.0;
        assert_eq!(scale(0.0).max(scale(10.0)), 0.0);
        let go = |integrator| {
            let mut y = y0.clone();
            let steps =
                integrate(&scheme, &scale, &mut y, 0.0..10.0, tol, integrator, None).unwrap();
            (steps, y)
        };
        let ((explicit, ye), (auto, ya)) = (go(Integrator::Tsit45), go(Integrator::Auto));
        eprintln!(
            "K0 zero at both ends: tsit45 {} steps {} rhs; auto {:?} {} rhs",
            explicit.steps, explicit.rhs_evals, auto.integrator, auto.rhs_evals
        );
        assert_eq!(auto.integrator, Integrator::Bdf);
        assert!(
            auto.rhs_evals < explicit.rhs_evals,
            "{} against {}",
            auto.rhs_evals,
            explicit.rhs_evals
        );
        for i in [0, 40, 41] {
            assert!(
                (ya[i] - ye[i]).abs() < 1e-4 * ye[i].abs().max(1.0),
                "cell {i}: {} against {}",
                ya[i],
                ye[i]
            );
        }
    }
}
