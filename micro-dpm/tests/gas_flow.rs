//! The gas solver against analytic viscous flows: plane Poiseuille flow
//! between the side walls of the pseudo-3D grid, and flow in a square
//! duct on the 3D grid (no slip on the front and back walls too). Empty
//! columns (ε = 1), no gravity, no particles: what is tested is the
//! viscous term, the walls, the pressure projection and the outlet.
//! `cargo test -p micro-dpm --test gas_flow` selects these.

use micro_dpm::bed::gas::{Gas, GasGrid};

const RHO: f64 = 1.21;
/// A viscous gas (ν = 8.3e-3 m²/s), so that the flow settles in a few
/// tenths of a second over a 3 cm channel (W²/ν = 0.11 s) and its
/// entrance length, ~0.6 W at Re = U W/ν = 0.36, is short.
const MU: f64 = 1e-2;
const U_IN: f64 = 0.1;
const WIDTH: f64 = 0.03;

/// Runs an empty column from plug flow to `t_s` with steps of `dt_s`.
fn settle(grid: GasGrid, dt_s: f64, t_s: f64) -> Gas {
    let mut gas = Gas::new(grid, RHO, MU, 0.0, U_IN, vec![1.0; grid.cells()]);
    let steps = (t_s / dt_s).round() as u64;
    for s in 0..steps {
        gas.step(dt_s, s).unwrap();
    }
    gas
}

/// −dp/dz in the developed part of the column (cells k0..k1, averaged
/// over the cross-section), Pa/m.
fn pressure_gradient(gas: &Gas, k0: usize, k1: usize) -> f64 {
    let g = gas.grid;
    let layer = |k: usize| {
        let mut sum = 0.0;
        for j in 0..g.ny {
            for i in 0..g.nx {
                sum += gas.p[g.cell(i, j, k)];
            }
        }
        sum / (g.nx * g.ny) as f64
    };
    (layer(k0) - layer(k1)) / ((k1 - k0) as f64 * g.dz)
}

/// Plane Poiseuille flow: w(x) = 6 U x (W − x)/W², −dp/dz = 12 μ U/W².
///
/// The discrete steady state is known exactly too. Central differences
/// are exact on a quadratic, and the no-slip wall (the mirror value −w_0
/// across it) is satisfied by w_i = a [x_i (W − x_i) + h²/4] at the
/// centres x_i = (i + ½) h; the mean flow U then fixes
/// a = U / (W²/6 + h²/3), so −dp/dz = 2 μ a = 12 μ U / (W² + 2h²). The
/// solver must meet that to its own tolerances (here 1e-4 of it: the
/// slowest viscous mode, e^(−π² ν t/W²), is ~1e-13 after 0.3 s) and the
/// analytic flow within the scheme's 2 (h/W)² (0.5 % at 20 cells). With
/// a wrong wall value (zero-gradient in place of the mirror), the
/// gradient is off by 100 %; with the viscous term's stencil off by a
/// factor, by that factor.
#[test]
fn the_pseudo_3d_gas_between_its_side_walls_is_plane_poiseuille_flow() {
    let nx = 20;
    let h = WIDTH / nx as f64;
    let grid = GasGrid::pseudo3d(nx, 30, h, 3e-3, 0.01);
    // explicit viscous limit ν δt (2/dx² + 2/dz²) < 1: δt < 1.1e-4 s
    let gas = settle(grid, 5e-5, 0.3);
    let analytic = 12.0 * MU * U_IN / (WIDTH * WIDTH);
    let discrete = 12.0 * MU * U_IN / (WIDTH * WIDTH + 2.0 * h * h);
    // developed: the entrance's disturbance decays over ~W/8 (Stokes
    // flow's first eigenmode), to ~1e-6 by 15 cells (4.5 cm, 1.5 W)
    let grad = pressure_gradient(&gas, 15, 28);
    assert!(
        (grad / discrete - 1.0).abs() < 1e-4,
        "−dp/dz = {grad} Pa/m against the scheme's {discrete} (analytic {analytic})"
    );
    assert!(
        (grad / analytic - 1.0).abs() < 2.0 * (h / WIDTH).powi(2) + 1e-4,
        "−dp/dz = {grad} Pa/m against the analytic {analytic}"
    );
    let a = U_IN / (WIDTH * WIDTH / 6.0 + h * h / 3.0);
    for k in [16, 20, 24] {
        for i in 0..nx {
            let x = (i as f64 + 0.5) * h;
            let w = gas.w[grid.w_face(i, 0, k)];
            let expected = a * (x * (WIDTH - x) + h * h / 4.0);
            assert!(
                (w - expected).abs() < 1e-4 * U_IN,
                "w at i = {i}, k = {k}: {w} m/s against {expected}"
            );
        }
    }
    // and the analytic profile within the scheme's 1.5 U (h/W)² (the
    // discrete profile's h²/4 shift and its a against 6U/W²)
    for i in 0..nx {
        let x = (i as f64 + 0.5) * h;
        let w = gas.w[grid.w_face(i, 0, 20)];
        let exact = 6.0 * U_IN * x * (WIDTH - x) / (WIDTH * WIDTH);
        assert!(
            (w - exact).abs() < 1.5 * U_IN * (h / WIDTH).powi(2) + 1e-4 * U_IN,
            "w at i = {i}: {w} m/s against the analytic {exact}"
        );
    }
    // the developed flow has no cross flow (the entrance has)
    for k in 15..30 {
        for i in 0..=nx {
            let u = gas.u[grid.u_face(i, 0, k)];
            assert!(u.abs() < 1e-4 * U_IN, "u at i = {i}, k = {k}: {u} m/s");
        }
    }
}

/// −dp/dz of laminar flow at mean speed U in a square duct of side 2a
/// (White, Viscous Fluid Flow, eq. 3-48):
/// Q = (4 a⁴ G / 3μ) [1 − (192/π⁵) Σ_(n odd) tanh(nπ/2)/n⁵], U = Q/(4a²).
fn square_duct_gradient(mu: f64, u: f64, side: f64) -> f64 {
    let a = side / 2.0;
    let series: f64 = (0..50)
        .map(|m| {
            let n = (2 * m + 1) as f64;
            (n * std::f64::consts::PI / 2.0).tanh() / n.powi(5)
        })
        .sum();
    let bracket = 1.0 - 192.0 / std::f64::consts::PI.powi(5) * series;
    3.0 * mu * u / (a * a * bracket)
}

/// The 3D gas in a square duct: no slip on all four walls. The pressure
/// gradient (analytic: 28.45 μ U/W² for the side W, the textbook
/// f Re = 56.9 on the hydraulic diameter) must converge at second order (the error falls ~4× from
/// 8 to 16 cells across), and the Richardson extrapolation of the two
/// must meet the analytic value within 0.3 % (an O(h⁴) remainder on these
/// grids). Without no slip on the front and back walls the flow would be
/// plane Poiseuille, 12 μ U/W², 2.4 times below the duct's.
#[test]
#[ignore = "slow: ~15 s, a 3D duct flow run to steady state"]
fn the_3d_gas_in_a_square_duct_has_the_duct_flow_pressure_drop() {
    let analytic = square_duct_gradient(MU, U_IN, WIDTH);
    assert!(
        (analytic * WIDTH * WIDTH / (MU * U_IN) - 28.45).abs() < 0.01,
        "{analytic}"
    );
    let mut grads = Vec::new();
    for n in [8, 16] {
        let h = WIDTH / n as f64;
        let grid = GasGrid {
            nx: n,
            ny: n,
            nz: 32,
            dx: h,
            dy: h,
            dz: 3.75e-3,
        };
        // ν δt (4/h² + 2/dz²) < 1
        let dt = 0.4 * h * h / (4.0 * MU / RHO);
        let gas = settle(grid, dt, 0.25);
        // 14 cells (5.25 cm, 1.75 W) above the inflow, as in the channel
        let grad = pressure_gradient(&gas, 14, 30);
        grads.push(grad);
        // front to back and side to side the same (a square duct)
        let k = 20;
        for j in 0..n {
            for i in 0..n {
                let w = gas.w[grid.w_face(i, j, k)];
                let mirror = gas.w[grid.w_face(j, i, k)];
                assert!(
                    (w - mirror).abs() < 1e-4 * U_IN,
                    "w({i}, {j}) {w} against w({j}, {i}) {mirror}"
                );
            }
        }
    }
    let (coarse, fine) = (grads[0] / analytic - 1.0, grads[1] / analytic - 1.0);
    println!("square duct: −dp/dz {grads:?} Pa/m (8, 16 cells across) against {analytic}");
    let order = (coarse / fine).log2();
    assert!(
        (1.7..2.3).contains(&order),
        "errors {coarse:e} (8 cells), {fine:e} (16 cells): order {order}"
    );
    let extrapolated = (4.0 * grads[1] - grads[0]) / 3.0;
    assert!(
        (extrapolated / analytic - 1.0).abs() < 3e-3,
        "extrapolated −dp/dz {extrapolated} Pa/m against {analytic}"
    );
    let plane = 12.0 * MU * U_IN / (WIDTH * WIDTH);
    assert!(
        grads[1] > 2.3 * plane,
        "the front and back walls hold the gas back: {} against the plane channel's {plane}",
        grads[1]
    );
}
