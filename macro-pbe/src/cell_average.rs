//! The cell average technique's birth term [T6.14–T6.22, docs/model.md §1.1].
//!
//! Step 1 (in [`crate::scheme::Scheme::eval`]) sums, per cell i, the birth
//! count B_i and birth volume V_i of the pairs whose newborn falls in the
//! cell. Step 2, here: the cell's newborns, of mean volume v̄_i = V_i / B_i,
//! go to the two pivots around v̄_i in the fractions that keep number and
//! volume,
//!
//! ```text
//! λ_i^±(v) = (v − x_{i±1}) / (x_i − x_{i±1})
//! ```
//!
//! (a fix of the study's formula, docs/model.md §1.1: x, not v̄, in the denominator).
//! v̄_i ≥ x_i shares with x_{i+1}, v̄_i < x_i with x_{i−1}; at v̄_i = x_i
//! both give everything to x_i, which is H(0) = 1/2 applied to both terms.
//! The last cell's upper neighbour lies off the grid (the next pivot the grid
//! would have): what goes there leaves the grid, and its volume is returned.
//!
//! A cell whose net birth count is not positive (small negative numbers
//! the integrator makes) still carries a birth volume: its count and volume
//! go to x_i and x_{i+1} by the same lever rule, so that number and volume
//! are kept whatever their signs.
//!
//! Written without v̄, each rule is linear in the cell's (B_i, V_i): with
//! partner pivot x_p, x_i receives (V_i − B_i x_p)/(x_i − x_p) and x_p the
//! rest of B_i. Only the choice of partner depends on the state (v̄_i
//! against x_i), so the birth term's exact derivative applies the same rule,
//! with the partners the state chose, to the derivatives of B and V
//! ([`distribute_linearised`], for the integrator's Jacobian).

use crate::grid::Grid;

/// Adds the cell-average birth term to `dy`; returns the volume rate (m³/s)
/// carried off the grid.
pub(crate) fn distribute(grid: &Grid, births: &[f64], volumes: &[f64], dy: &mut [f64]) -> f64 {
    distribute_linearised(grid, births, volumes, births, volumes, dy)
}

/// Per-cell numbers and volumes (e.g. the integrals of a continuous
/// density over each cell) as numbers at the pivots, both kept: each
/// cell's content goes to the pivots around its mean volume by the same
/// lever rule as the newborns. What a last cell would send past the last
/// pivot is dropped (a grid is sized so that this is negligible).
pub fn onto_pivots(grid: &Grid, numbers: &[f64], volumes: &[f64]) -> Vec<f64> {
    let mut n = vec![0.0; grid.cells()];
    distribute(grid, numbers, volumes, &mut n);
    n
}

/// Distributes the counts `births` and volumes `volumes` with the partner
/// pivots that `base_births` and `base_volumes` choose, adding to `dy`;
/// returns the volume rate carried off the grid. With the base equal to
/// the counts this is the birth term; with the counts' derivatives it is
/// the birth term's derivative.
pub(crate) fn distribute_linearised(
    grid: &Grid,
    base_births: &[f64],
    base_volumes: &[f64],
    births: &[f64],
    volumes: &[f64],
    dy: &mut [f64],
) -> f64 {
    let x = &grid.pivots;
    let n = x.len();
    let beyond = grid.beyond();
    let mut lost = 0.0;
    for i in 0..n {
        let (b, v) = (births[i], volumes[i]);
        if b == 0.0 && v == 0.0 {
            continue;
        }
        // v̄ ≥ x_i (or no positive count): share with the pivot above
        let (bb, bv) = (base_births[i], base_volumes[i]);
        if bb <= 0.0 || bv >= bb * x[i] {
            let up = if i + 1 < n { x[i + 1] } else { beyond };
            let to_i = (v - b * up) / (x[i] - up);
            dy[i] += to_i;
            if i + 1 < n {
                dy[i + 1] += b - to_i;
            } else {
                lost += (b - to_i) * up;
            }
        } else if i > 0 {
            let down = x[i - 1];
            let to_i = (v - b * down) / (x[i] - down);
            dy[i] += to_i;
            dy[i - 1] += b - to_i;
        } else {
            // below the first pivot: cannot happen (newborns are ≥ 2 x_1)
            dy[0] += v / x[0];
        }
    }
    lost
}

#[cfg(test)]
mod tests {
    use crate::grid::Grid;
    use crate::kernels::Shape;
    use crate::scheme::{Method, Scheme};

    /// With some cell numbers slightly negative (as an integrator leaves
    /// them), the birth term still returns every volume the deaths remove:
    /// Σ ẏ_i x_i plus the volume leaving the grid is zero to round-off of
    /// the gross volume flux.
    #[test]
    fn the_volume_balance_holds_with_negative_cell_numbers() {
        for grid in [
            Grid::geometric(30, 2f64.sqrt(), 1e-9).unwrap(),
            Grid::uniform(40, 1e-9).unwrap(),
        ] {
            let n = grid.cells();
            let scheme = Scheme::new(Method::CellAverage, grid.clone(), Shape::Shear).unwrap();
            // a start, one cell of it slightly negative: the newborns of
            // that cell with the others land where no positive pair does
            let y: Vec<f64> = (0..n)
                .map(|i| match i {
                    0 | 2 => 1e3,
                    1 => -1e-3,
                    _ => 0.0,
                })
                .chain([0.0])
                .collect();
            let mut dy = vec![0.0; n + 1];
            let mut work = vec![0.0; 2 * n];
            scheme.eval(1.0, &y, &mut dy, &mut work);
            let net: f64 = (0..n).map(|i| dy[i] * grid.pivots[i]).sum::<f64>() + dy[n] * grid.v0_m3;
            // the gross flux: what the deaths alone remove
            let mut deaths = vec![0.0; n + 1];
            let only_deaths: Vec<f64> = y.iter().map(|v| v.abs()).collect();
            scheme.eval(1.0, &only_deaths, &mut deaths, &mut work);
            let gross: f64 = (0..n).map(|i| (deaths[i] * grid.pivots[i]).abs()).sum();
            assert!(
                net.abs() < 1e-13 * gross,
                "{:?}: net volume rate {net:e} against {gross:e}",
                grid.kind
            );
        }
    }
}
