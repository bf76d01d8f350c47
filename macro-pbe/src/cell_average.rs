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

use crate::grid::{Grid, GridKind};

/// Adds the cell-average birth term to `dy`; returns the volume rate (m³/s)
/// carried off the grid.
pub(crate) fn distribute(grid: &Grid, births: &[f64], volumes: &[f64], dy: &mut [f64]) -> f64 {
    let x = &grid.pivots;
    let n = x.len();
    let beyond = match grid.kind {
        GridKind::Uniform => x[n - 1] + grid.v0_m3,
        GridKind::Geometric { ratio } => x[n - 1] * ratio,
    };
    let mut lost = 0.0;
    for i in 0..n {
        let b = births[i];
        if b <= 0.0 {
            continue;
        }
        let vbar = volumes[i] / b;
        if vbar >= x[i] {
            let up = if i + 1 < n { x[i + 1] } else { beyond };
            let to_i = (vbar - up) / (x[i] - up);
            dy[i] += b * to_i;
            if i + 1 < n {
                dy[i + 1] += b * (1.0 - to_i);
            } else {
                lost += b * (1.0 - to_i) * up;
            }
        } else if i > 0 {
            let to_i = (vbar - x[i - 1]) / (x[i] - x[i - 1]);
            dy[i] += b * to_i;
            dy[i - 1] += b * (1.0 - to_i);
        } else {
            // below the first pivot: cannot happen (newborns are ≥ 2 x_1)
            dy[0] += b * vbar / x[0];
        }
    }
    lost
}
