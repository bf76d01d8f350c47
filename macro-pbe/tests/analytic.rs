//! The solver against the exact results of docs/model.md §1.2, and where methods fail.

use macro_pbe::exact;
use macro_pbe::grid::Grid;
use macro_pbe::integrate::{Integrator, Tolerances};
use macro_pbe::kernels::Shape;
use macro_pbe::problems::{Problem, relative_l1, solve};
use macro_pbe::scheme::Method;
use macro_pbe::solver::{PbeSolver, Rate, SolveError, SolverConfig};
use schemas::messages::K0Model;
use schemas::scene::GridChoice;

fn config(method: Method, grid: GridChoice, cells: usize, ratio: f64, rtol: f64) -> SolverConfig {
    SolverConfig {
        method,
        grid,
        cells,
        ratio,
        integrator: Integrator::Tsit45,
        tol: Tolerances {
            rtol,
            atol: rtol * 1e-3,
        },
        max_lost_volume_fraction: 1e-3,
    }
}

fn geometric(p: Problem, method: Method, ratio: f64) -> SolverConfig {
    config(
        method,
        GridChoice::Geometric,
        p.cells_for_ratio(ratio),
        ratio,
        1e-10,
    )
}

#[test]
fn constant_kernel_discrete_is_exact_to_1e_10() {
    let p = Problem::ConstantDiscrete;
    for integrator in [Integrator::Tsit45, Integrator::Bdf] {
        let mut c = config(Method::ExactDiscrete, GridChoice::Uniform, 400, 1.0, 1e-13);
        c.integrator = integrator;
        c.tol.atol = 1e-14;
        let out = solve(p, c).unwrap();
        let exact = p.exact_cells(&out.grid).unwrap();
        // 400 cells: the births are by FFT, whose round-off is absolute,
        // ~1e-16 of the largest entries (N0 = 1000), so classes far below
        // N0 (N_30 = 4.7e-7) are held to 1e-10 of themselves plus 1e-13
        let worst = (0..30)
            .map(|k| (out.numbers[k] - exact[k]).abs() / (exact[k] + 1e-3))
            .fold(0.0, f64::max);
        let limit = if integrator == Integrator::Bdf {
            1e-8
        } else {
            1e-10
        };
        assert!(
            worst < limit,
            "{integrator:?}: largest relative error over k ≤ 30: {worst:e}"
        );
    }
}

/// Relative L1 error of cell numbers at t_end on geometric grids of ratio
/// 2^(1/q), q = 1, 2, 4, 8.
fn errors(p: Problem, method: Method) -> Vec<f64> {
    [1.0, 2.0, 4.0, 8.0]
        .iter()
        .map(|q| {
            let out = solve(p, geometric(p, method, 2f64.powf(1.0 / q))).unwrap();
            relative_l1(&out.numbers, &p.exact_cells(&out.grid).unwrap())
        })
        .collect()
}

fn orders(e: &[f64]) -> Vec<f64> {
    e.windows(2).map(|w| (w[0] / w[1]).log2()).collect()
}

#[test]
fn cell_average_and_fixed_pivot_converge_on_scott_and_golovin() {
    for p in [Problem::ConstantScott, Problem::SumGolovin] {
        let ca = errors(p, Method::CellAverage);
        let fp = errors(p, Method::FixedPivot);
        let (oca, ofp) = (orders(&ca), orders(&fp));
        eprintln!(
            "{}: CA errors {ca:?} orders {oca:?}; FP errors {fp:?} orders {ofp:?}",
            p.name()
        );
        // both converge, at an observed order above 1 over the three
        // halvings of ln r (cell average's error is not monotone from one
        // grid to the next: it depends on where the cells' mean volumes fall
        // between pivots; on the constant kernel its orders are 1.05, 2.6,
        // 0.71), and fixed pivot near 2 on the finer grids
        let overall = |e: &[f64]| (e[0] / e[3]).log2() / 3.0;
        assert!(
            overall(&ca) > 1.0 && overall(&fp) > 1.0,
            "{}: CA {ca:?} FP {fp:?}",
            p.name()
        );
        assert!(
            *ofp.last().unwrap() > 1.8,
            "{}: FP orders {ofp:?}",
            p.name()
        );
        // CA at least as accurate as FP on the coarse grids (r = 2, √2)
        assert!(
            ca[0] <= fp[0] && ca[1] <= fp[1],
            "{}: CA {ca:?} FP {fp:?}",
            p.name()
        );
    }
}

/// The shear kernel (the one the coupled runs use), which has no closed
/// form: errors on geometric grids of ratio 2, √2 and 2^(1/4) against the
/// converged 2^(1/16) reference put on each grid with number and volume
/// kept ([`macro_pbe::problems::on_grid`]). Measured: CA 1.25e-2, 6.1e-3,
/// 1.9e-3 (orders 1.04, 1.68), FP 4.5e-2, 1.3e-2, 3.5e-3 (1.81, 1.86). Held:
/// overall orders above 1.2 (CA) and 1.6 (FP, second order on geometric
/// grids) over the two halvings of ln r, and CA at least as accurate as FP
/// on every grid.
#[test]
fn cell_average_and_fixed_pivot_converge_on_the_shear_kernel() {
    let p = Problem::Shear;
    let reference = macro_pbe::problems::reference(p, &[p.t_end()], p.x_max()).unwrap();
    let errors = |method: Method| -> Vec<f64> {
        [1.0, 2.0, 4.0]
            .iter()
            .map(|q| {
                let out = solve(p, geometric(p, method, 2f64.powf(1.0 / q))).unwrap();
                let exact = macro_pbe::problems::on_grid(&reference[0], &out.grid);
                relative_l1(&out.numbers, &exact)
            })
            .collect()
    };
    let (ca, fp) = (errors(Method::CellAverage), errors(Method::FixedPivot));
    let (oca, ofp) = (orders(&ca), orders(&fp));
    eprintln!("shear: CA errors {ca:?} orders {oca:?}; FP errors {fp:?} orders {ofp:?}");
    let overall = |e: &[f64]| (e[0] / e[2]).log2() / 2.0;
    assert!(
        overall(&ca) > 1.2 && overall(&fp) > 1.6,
        "CA {ca:?} FP {fp:?}"
    );
    assert!(
        ca.iter().zip(&fp).all(|(c, f)| c <= f),
        "CA {ca:?} FP {fp:?}"
    );
}

#[test]
fn moments_follow_scott_and_golovin() {
    let p = Problem::SumGolovin;
    let out = solve(p, geometric(p, Method::CellAverage, 2f64.powf(0.125))).unwrap();
    let mu0: f64 = out.numbers.iter().sum();
    let mu1: f64 = out
        .numbers
        .iter()
        .zip(&out.grid.pivots)
        .map(|(n, x)| n * x)
        .sum();
    let exact0 = exact::sum_mu0(1.0, 1.0, 1.0, p.t_end());
    assert!((mu0 - exact0).abs() < 1e-3 * exact0, "μ0 {mu0} vs {exact0}");
    // μ1 of the start on the grid is kept to round-off
    let g = out.grid.clone();
    let start: f64 = p
        .initial(&g)
        .iter()
        .zip(&g.pivots)
        .map(|(n, x)| n * x)
        .sum();
    assert!((mu1 - start).abs() < 1e-10 * start, "μ1 {mu1} vs {start}");
    let p = Problem::ConstantScott;
    let out = solve(p, geometric(p, Method::CellAverage, 2f64.powf(0.25))).unwrap();
    let mu0: f64 = out.numbers.iter().sum();
    let exact0 = 1.0 / (1.0 + p.t_end() / 2.0);
    assert!(
        (mu0 - exact0).abs() < 1e-3 * exact0,
        "Scott μ0 {mu0} vs {exact0}"
    );
}

fn product_solver(method: Method, cells: usize) -> (PbeSolver, Rate, [f64; 3]) {
    // exponential start, β2 = 1: μ2(0) = 2, t_g = 0.5
    let mut c = config(method, GridChoice::Geometric, cells, 2f64.powf(0.5), 1e-9);
    c.integrator = Integrator::Auto;
    let grid = Grid::geometric(cells, c.ratio, 1e-3).unwrap();
    let n = Problem::ConstantScott.initial(&grid);
    let m: Vec<f64> = (0..3)
        .map(|p| n.iter().zip(&grid.pivots).map(|(a, x)| a * x.powi(p)).sum())
        .collect();
    let s = PbeSolver::from_numbers(c, Shape::Product, 1e-3, 0.0, &n).unwrap();
    let rate = Rate {
        k0: K0Model::constant(1.0),
        coefficient: 1.0,
        bed_volume_m3: 1.0,
    };
    (s, rate, [m[0], m[1], m[2]])
}

#[test]
fn product_kernel_moments_before_gelation() {
    let (mut s, rate, m) = product_solver(Method::CellAverage, 70);
    let t = 0.2; // t_g = 1/(β2 μ2(0)) ≈ 0.5
    s.advance_to(t, rate).unwrap();
    let n = s.numbers();
    let x = &s.grid().pivots;
    let mu0: f64 = n.iter().sum();
    let mu2: f64 = n.iter().zip(x).map(|(a, x)| a * x * x).sum();
    let (e0, e2) = exact::product_moments(m[0], m[1], m[2], 1.0, t);
    assert!((mu0 - e0).abs() < 2e-3 * e0, "μ0 {mu0} vs {e0}");
    assert!((mu2 - e2).abs() < 3e-2 * e2, "μ2 {mu2} vs {e2}");
}

/// Past the gel time a finite grid cannot keep μ1: every method must stop
/// with the volume-lost error instead of returning numbers, near t_g, and
/// cheaply, on a grid of 56 cells and on one of 80 (√2 ratio: the last
/// pivot 2^39.5 V0, whose cells' loss rates are ~10^9 1/s). On the 80-cell
/// grid, with a forward-difference Jacobian, cell average's BDF ran out of
/// 200 000 steps (1.9 million right-hand sides, blaming the explicit
/// method) and fixed pivot's failed Newton at 0.88 t_g after 19 million;
/// with the exact Jacobian both stop at the limit within ~2000.
#[test]
fn past_the_gel_time_every_method_says_so() {
    for cells in [56, 80] {
        for method in [Method::CellAverage, Method::FixedPivot] {
            let (mut s, rate, m) = product_solver(method, cells);
            let tg = 1.0 / m[2];
            let (mut t, mut rhs) = (0.0, 0);
            let err = loop {
                t += 0.1 * tg;
                match s.advance_to(t, rate) {
                    Ok(stats) if t < 5.0 * tg => rhs += stats.rhs_evals,
                    Ok(_) => panic!("{method:?}: no failure reported by 5 t_g"),
                    Err(e) => break e,
                }
            };
            let SolveError::VolumeLost { t_s, .. } = err else {
                panic!("{method:?} on {cells} cells: {err}");
            };
            assert!(
                t_s > 0.9 * tg && t_s < 1.1 * tg,
                "{method:?} on {cells} cells: stopped at {} t_g: {err}",
                t_s / tg
            );
            assert!(
                rhs < 50_000,
                "{method:?} on {cells} cells: {rhs} right-hand sides"
            );
            eprintln!(
                "{method:?} on {cells} cells: stopped at {:.4} t_g after {rhs} right-hand sides",
                t_s / tg
            );
        }
    }
}

/// The gelation stop does not depend on how often the solver is fed:
/// with windows of 0.5 t_g or of 0.01 t_g, each method stops where the
/// lost volume crosses the limit (0.1 %), at the same time to 1e-4 t_g,
/// and reports the limit, not what a long window carried past it. (Checked
/// only at each window's end, the long windows stopped FP at 1.0 t_g with
/// 2.9 % gone and CA at 1.5 t_g with 23 % gone; the short ones CA at
/// 1.01 t_g with 0.30 %. Now: FP at 0.9261 t_g, CA at 1.0045 t_g.)
#[test]
fn the_gelation_stop_is_where_the_limit_is_crossed_whatever_the_window() {
    for method in [Method::CellAverage, Method::FixedPivot] {
        let stop = |window_tg: f64| {
            let (mut s, rate, m) = product_solver(method, 56);
            let tg = 1.0 / m[2];
            let mut t = 0.0;
            loop {
                t += window_tg * tg;
                match s.advance_to(t, rate) {
                    Ok(_) if t < 5.0 * tg => continue,
                    Ok(_) => panic!("{method:?}: no failure reported by 5 t_g"),
                    Err(SolveError::VolumeLost {
                        t_s,
                        percent,
                        limit_percent,
                        ..
                    }) => break (t_s / tg, percent, limit_percent),
                    Err(e) => panic!("{method:?}: {e}"),
                }
            }
        };
        let (long, short) = (stop(0.5), stop(0.01));
        eprintln!("{method:?}: windows of 0.5 t_g stop at {long:?}, of 0.01 t_g at {short:?}");
        assert!(
            (long.0 - short.0).abs() < 1e-4,
            "{method:?}: stops at {} and {} t_g",
            long.0,
            short.0
        );
        // a regression pin, not a check of the physics: where each method
        // stopped when the README's figures were made (56 cells, √2 grid,
        // 0.1 %), the code's own output then; the checks are the window
        // independence above and the loss at the stop below (and the
        // stops come before the gel point t_g of the product kernel, whose
        // moments diverge there)
        let said = match method {
            Method::FixedPivot => 0.9261,
            _ => 1.0045,
        };
        for (t, percent, limit) in [long, short] {
            assert!(
                (t - said).abs() < 1e-3,
                "{method:?}: stop at {t} t_g, README says {said}"
            );
            assert!(
                (percent - limit).abs() < 1e-3 * limit,
                "{method:?}: {percent} % lost at the stop, limit {limit} %"
            );
        }
    }
}

/// A large K0·N makes the explicit method crawl where time scales separate:
/// Brownian kernel, 1000 small particles (V0) among 1000 large ones
/// (2^40 V0). The large ones sweep up the small ones ~10^4 times faster
/// ((x_L/x_s)^⅓ = 2^(40/3)) than they collide among themselves; once the
/// small ones are gone their decay mode stays, so an explicit step is held to
/// |hλ| ≲ 3.5 for the whole run while BDF's is not. Auto picks BDF.
#[test]
fn stiffness_explicit_crawls_implicit_does_not_and_auto_chooses_bdf() {
    let run = |integrator, k0: f64| {
        let mut c = config(Method::CellAverage, GridChoice::Geometric, 56, 2.0, 1e-6);
        c.integrator = integrator;
        c.tol.atol = 1e-9;
        let mut n = vec![0.0; 56];
        n[0] = 1e3;
        n[40] = 1e3;
        let mut s = PbeSolver::from_numbers(c, Shape::Brownian, 1.0, 0.0, &n).unwrap();
        // large–large: 4 c N_L t / 2 = k0 over the run
        let rate = Rate {
            k0: K0Model::constant(k0),
            coefficient: 5e-5,
            bed_volume_m3: 1.0,
        };
        let stats = s.advance_to(10.0, rate).unwrap();
        (stats, s.numbers().to_vec())
    };
    let (ex, nex) = run(Integrator::Tsit45, 1.0);
    let (im, nim) = run(Integrator::Bdf, 1.0);
    let (auto, _) = run(Integrator::Auto, 1.0);
    eprintln!(
        "stiff: tsit45 {} steps {} rhs; bdf {} steps {} rhs; auto picked {}",
        ex.steps, ex.rhs_evals, im.steps, im.rhs_evals, auto.method
    );
    assert!(
        ex.steps > 3 * im.steps,
        "tsit45 {} vs bdf {}",
        ex.steps,
        im.steps
    );
    assert!(
        ex.rhs_evals > 4 * im.rhs_evals,
        "tsit45 {} vs bdf {}",
        ex.rhs_evals,
        im.rhs_evals
    );
    // the same answer
    let (m0e, m0i): (f64, f64) = (nex.iter().sum(), nim.iter().sum());
    assert!((m0e - m0i).abs() < 1e-4 * m0e, "{m0e} vs {m0i}");
    assert!(auto.method.ends_with("/bdf"), "{}", auto.method);
    let (mild, _) = run(Integrator::Auto, 1e-6);
    assert!(mild.method.ends_with("/tsit45"), "{}", mild.method);
}

/// `auto` chooses by stiffness, not by step count: a non-stiff run that
/// needs many steps for accuracy alone (constant kernel, exact discrete,
/// rtol 1e-13) stays explicit and costs about what Tsit45 alone costs
/// (with a 300-step rule it went to BDF: 51.5 s against 2.4 s).
#[test]
fn auto_chooses_by_stiffness_not_by_step_count() {
    // constant kernel, 1000 monomers, β0 = 2e-3, to τ = 40
    let discrete = |integrator| {
        let mut c = config(Method::ExactDiscrete, GridChoice::Uniform, 400, 1.0, 1e-13);
        c.tol.atol = 1e-13;
        c.integrator = integrator;
        let mut n = vec![0.0; 400];
        n[0] = 1000.0;
        let mut s = PbeSolver::from_numbers(c, Shape::Constant, 1.0, 0.0, &n).unwrap();
        let rate = Rate {
            k0: K0Model::constant(1.0),
            coefficient: 2e-3,
            bed_volume_m3: 1.0,
        };
        let stats = s.advance_to(20.0, rate).unwrap();
        let exact10 = exact::constant_discrete(10, 1000.0, 2e-3, 20.0);
        assert!(
            (s.numbers()[9] - exact10).abs() < 1e-9 * exact10,
            "N_10 {} against {exact10}",
            s.numbers()[9]
        );
        stats
    };
    let (explicit, auto) = (discrete(Integrator::Tsit45), discrete(Integrator::Auto));
    eprintln!(
        "discrete rtol 1e-13: tsit45 {} steps {} rhs; auto {} {} rhs",
        explicit.steps, explicit.rhs_evals, auto.method, auto.rhs_evals
    );
    assert!(
        explicit.steps > 300,
        "the check needs a long explicit run: {} steps",
        explicit.steps
    );
    assert!(auto.method.ends_with("tsit45"), "{}", auto.method);
    assert!(
        auto.rhs_evals < explicit.rhs_evals + 100,
        "{} against {}",
        auto.rhs_evals,
        explicit.rhs_evals
    );
}

/// Fixed pivot's grid end: a newborn past the last pivot is levered
/// between it and the pivot the grid would have next (that share leaves,
/// counted), as cell average does. Dropping it whole left the last cell a
/// loss rate of ~x_I N with no birth to balance it (1.3e5 1/s on the sum
/// kernel's r = 2 grid, every other cell ~1), and Tsit45 took 26 630 steps
/// (172 670 right-hand sides) where cell average takes 25. Now fixed pivot
/// is as cheap as cell average, its error the same as BDF's, its volume
/// (on the grid plus off it) kept to round-off.
#[test]
fn fixed_pivot_at_the_grid_end_is_not_stiff_and_keeps_volume() {
    for p in [Problem::SumGolovin, Problem::Shear] {
        for ratio in [2.0, 2f64.sqrt()] {
            let mut c = geometric(p, Method::FixedPivot, ratio);
            c.tol = Tolerances {
                rtol: 1e-6,
                atol: 1e-9,
            };
            let run = |integrator| {
                let mut c = c.clone();
                c.integrator = integrator;
                let grid = c.grid(p.v0()).unwrap();
                let start: f64 = p
                    .initial(&grid)
                    .iter()
                    .zip(&grid.pivots)
                    .map(|(n, x)| n * x)
                    .sum();
                let mut s =
                    PbeSolver::from_numbers(c, p.shape(), p.v0(), 0.0, &p.initial(&grid)).unwrap();
                let stats = s.advance_to(p.t_end(), p.rate()).unwrap();
                let kept: f64 = s
                    .numbers()
                    .iter()
                    .zip(&s.grid().pivots)
                    .map(|(n, x)| n * x)
                    .sum::<f64>()
                    + s.volume_lost_m3();
                assert!(
                    (kept - start).abs() < 1e-12 * start,
                    "{} r = {ratio}: volume {kept} against {start}",
                    p.name()
                );
                (stats, s.numbers().to_vec())
            };
            let ((explicit, ne), (implicit, ni)) = (run(Integrator::Tsit45), run(Integrator::Bdf));
            eprintln!(
                "{} r = {ratio:.3}: tsit45 {} steps {} rhs, bdf {} steps",
                p.name(),
                explicit.steps,
                explicit.rhs_evals,
                implicit.steps
            );
            assert!(
                explicit.steps < 100,
                "{} r = {ratio}: {} explicit steps",
                p.name(),
                explicit.steps
            );
            let diff = relative_l1(&ne, &ni);
            assert!(
                diff < 1e-4,
                "{} r = {ratio}: tsit45 and bdf differ by {diff}",
                p.name()
            );
        }
    }
}

/// The exponential start (N0 = x0 = 1: μ0 = μ1 = 1) on the grids of the
/// bench keeps its volume to the quadrature's 1e-9: number and volume of
/// each cell go to the pivots around its mean volume. Lumping each cell's
/// number at its pivot moved μ1 by +2.0, +0.5 and +0.2 % on ratio 2, √2
/// and ⁴√2 grids. The number is kept too but for the first cell's, which
/// reaches down to 0, below the first pivot: there only the volume can
/// be kept (the number falls short by ∫₀^e (1 − x/x_1) e^(−x) dx over the
/// first cell [0, e), 4–5e-4 on these grids, whose first pivot is 1e-3).
#[test]
fn the_start_on_the_grid_keeps_number_and_volume() {
    for q in [1.0, 2.0, 4.0] {
        let p = Problem::ConstantScott;
        let grid = geometric(p, Method::CellAverage, 2f64.powf(1.0 / q))
            .grid(p.v0())
            .unwrap();
        let n = p.initial(&grid);
        let mu0: f64 = n.iter().sum();
        let mu1: f64 = n.iter().zip(&grid.pivots).map(|(a, x)| a * x).sum();
        let x1 = grid.pivots[0];
        let e = grid.edges[1];
        let short = exact::integrate(|x| (1.0 - x / x1) * (-x).exp(), 0.0, e, 64);
        eprintln!(
            "r = 2^(1/{q}): μ0 − 1 = {:e}, μ1 − 1 = {:e}, first cell's shortfall {short:e}",
            mu0 - 1.0,
            mu1 - 1.0
        );
        assert!((mu1 - 1.0).abs() < 1e-9, "r = 2^(1/{q}): μ1 {mu1}");
        assert!(
            (mu0 - 1.0 + short).abs() < 1e-9,
            "r = 2^(1/{q}): μ0 {mu0}, shortfall {short}"
        );
    }
}
