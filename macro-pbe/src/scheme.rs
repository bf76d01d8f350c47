//! The semi-discrete aggregation equation on a grid: one right-hand side for
//! the three methods, from pair tables built once per grid and kernel.
//!
//! For every pair of cells j ≤ k the table holds w_jk = (1 − δ_jk/2) shape(x_j, x_k)
//! and where the newborn x_j + x_k goes; a right-hand side is then one pass
//! over the pairs: the pair's rate r = scale · w_jk N_j N_k is a death in j
//! and in k (twice in j when j = k, as D_i = N_i Σ_k β_ik N_k [T6.22]) and a
//! birth placed by the method:
//! * exact discrete (uniform grid only): on the pivot x_j + x_k [T2.3];
//! * fixed pivot (Kumar & Ramakrishna 1996): split between the two pivots
//!   around x_j + x_k keeping number and volume ([`crate::fixed_pivot`]);
//! * cell average [T6.14–T6.22]: summed per cell into birth count and volume,
//!   then given to the pivots around the cell's mean newborn volume
//!   ([`crate::cell_average`]).
//!
//! Newborns past the grid leave it; the state's last component integrates
//! the volume they carry (in units of V0), so number and volume balances can
//! be checked and reported.

use crate::grid::Grid;
use crate::kernels::Shape;

pub use schemas::scene::PbeMethod as Method;

/// Marks a newborn that leaves the grid.
pub(crate) const OUT: u32 = u32::MAX;

#[derive(Debug, Clone)]
pub struct Scheme {
    pub method: Method,
    pub grid: Grid,
    pub shape: Shape,
    pub(crate) j: Vec<u32>,
    pub(crate) k: Vec<u32>,
    pub(crate) w: Vec<f64>,
    /// x_j + x_k, m³.
    pub(crate) v: Vec<f64>,
    /// Exact / FP: lower pivot of the newborn; CA: its cell. OUT: off the grid.
    pub(crate) dest: Vec<u32>,
    /// FP: fraction to `dest` (the rest to dest + 1). Exact: 1.
    pub(crate) frac: Vec<f64>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "the exact discrete method needs a uniform grid (pivots k·V0); use cell-average or fixed-pivot on a geometric grid"
)]
pub struct NeedsUniformGrid;

impl Scheme {
    pub fn new(method: Method, grid: Grid, shape: Shape) -> Result<Self, NeedsUniformGrid> {
        if method == Method::ExactDiscrete && !grid.is_integer_classes() {
            return Err(NeedsUniformGrid);
        }
        let n = grid.cells();
        let pairs = n * (n + 1) / 2;
        let mut s = Scheme {
            method,
            shape,
            j: Vec::with_capacity(pairs),
            k: Vec::with_capacity(pairs),
            w: Vec::with_capacity(pairs),
            v: Vec::with_capacity(pairs),
            dest: Vec::with_capacity(pairs),
            frac: Vec::with_capacity(pairs),
            grid,
        };
        let x = s.grid.pivots.clone();
        for j in 0..n {
            for k in j..n {
                let v = x[j] + x[k];
                let weight = if j == k { 0.5 } else { 1.0 };
                let (dest, frac) = match method {
                    Method::ExactDiscrete => {
                        // pivots are (i+1)·V0, so x_j + x_k is pivot j + k + 1
                        let i = j + k + 1;
                        if i < n { (i as u32, 1.0) } else { (OUT, 0.0) }
                    }
                    Method::FixedPivot => crate::fixed_pivot::split(&x, v),
                    Method::CellAverage => (s.grid.cell_of(v).map_or(OUT, |c| c as u32), 0.0),
                };
                s.j.push(j as u32);
                s.k.push(k as u32);
                s.w.push(weight * shape.eval(x[j], x[k]));
                s.v.push(v);
                s.dest.push(dest);
                s.frac.push(frac);
            }
        }
        Ok(s)
    }

    pub fn cells(&self) -> usize {
        self.grid.cells()
    }

    /// State length: the cells' numbers, then the volume lost / V0.
    pub fn state_len(&self) -> usize {
        self.cells() + 1
    }

    /// Pairs in the table.
    pub fn pairs(&self) -> usize {
        self.w.len()
    }

    /// dy/dt at state `y` with rate constants β_jk = scale · shape(x_j, x_k).
    /// `work` must have 2 · cells entries (CA's birth count and volume).
    pub fn eval(&self, scale: f64, y: &[f64], dy: &mut [f64], work: &mut [f64]) {
        let n = self.cells();
        dy.fill(0.0);
        if scale == 0.0 {
            return;
        }
        let inv_v0 = 1.0 / self.grid.v0_m3;
        let mut lost = 0.0;
        // The table is row-major (j, then k ≥ j): row j's deaths accumulate
        // in a register, and empty rows (most of a grid early on) are skipped.
        let (births, volumes) = work.split_at_mut(n);
        if self.method == Method::CellAverage {
            births.fill(0.0);
            volumes.fill(0.0);
        }
        let mut p = 0;
        for j in 0..n {
            let row = n - j;
            let yj = scale * y[j];
            if yj == 0.0 {
                p += row;
                continue;
            }
            let mut dj = 0.0;
            for k in j..n {
                let r = yj * self.w[p] * y[k];
                dj += r;
                dy[k] -= r;
                let d = self.dest[p];
                if d == OUT {
                    lost += r * self.v[p];
                } else if self.method == Method::CellAverage {
                    births[d as usize] += r;
                    volumes[d as usize] += r * self.v[p];
                } else {
                    let f = self.frac[p];
                    dy[d as usize] += r * f;
                    if f < 1.0 {
                        dy[d as usize + 1] += r * (1.0 - f);
                    }
                }
                p += 1;
            }
            dy[j] -= dj;
        }
        if self.method == Method::CellAverage {
            lost += crate::cell_average::distribute(&self.grid, births, volumes, dy);
        }
        dy[n] = lost * inv_v0;
    }
}
