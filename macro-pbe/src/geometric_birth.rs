//! The cell average and fixed pivot birth terms on geometric grids by
//! prefix sums, for separable kernels [docs/model.md §1.1].
//!
//! On a geometric grid the newborn of a pair j < k, x_j + x_k =
//! x_k (1 + r^(j−k)), leaves k's neighbourhood only when j is within a
//! few cells of k: for j ≤ J_k it lands in cell k (cell average) or
//! between the pivots x_k and x_(k+1) (fixed pivot). There the method
//! places it linearly in x_j:
//!
//! * fixed pivot: x_k receives the fraction 1 − x_j/Δ_k, x_(k+1) the rest
//!   (Δ_k = x_(k+1) − x_k, or the grid's next pivot past the last);
//! * cell average: cell k's birth count gains the pair's rate, its birth
//!   volume the rate times x_k + x_j.
//!
//! With a kernel β(x, y) = Σ c x^a y^b, the sums over those partners,
//! Σ_(j ≤ J_k) β(x_j, x_k) N_j N_k (1, x_j), are Σ c x_k^b N_k times the
//! prefix sums Σ_(j ≤ J_k) x_j^a N_j and x_j^(a+1) N_j: O(I) for all k
//! together. Their deaths in j are suffix sums over the k that take j as a
//! far partner. The pairs near the diagonal (j > J_k: two or three cells on
//! a √2 grid, ten on a ⁴√2 one) stay in the scheme's pair table, placed as
//! before, so a right-hand side is O(I · band) in place of O(I²).
//!
//! J_k is found with the same placement rules the pair table uses
//! ([`crate::fixed_pivot::split`], [`crate::grid::Grid::cell_of`]), so
//! every pair goes where the table would send it: the two differ only in
//! the order of the sums (round-off).

use crate::grid::Grid;
use crate::scheme::Method;

/// A term c · x_j^a · x_k^b, exponents as indices into `powers`; `a1` is
/// the index of a + 1 (the partner's volume times its term).
#[derive(Debug, Clone, Copy)]
struct Term {
    c: f64,
    a: usize,
    b: usize,
    a1: usize,
}

/// At most this many distinct exponents (shear: 0, ⅓, ⅔, 1, 4/3, 5/3, 2).
const MAX_EXPONENTS: usize = 12;

#[derive(Debug)]
pub(crate) struct GeometricBirth {
    method: Method,
    terms: Vec<Term>,
    /// x_i^e for each distinct exponent e.
    powers: Vec<Vec<f64>>,
    /// Row k's far partners are j < far_end[k]; nondecreasing in k.
    far_end: Vec<usize>,
    /// 1 / Δ_k, Δ_k = x_(k+1) − x_k (the grid's next pivot past the last).
    inv_gap: Vec<f64>,
    /// The grid's next pivot past the last, where fixed pivot's share of
    /// the last cell's newborns goes (off the grid).
    beyond: f64,
    pivots: Vec<f64>,
}

impl GeometricBirth {
    /// The far partners of every row, if `method` places by cell (CA) or
    /// pivot (FP) and the kernel is separable (`terms` as
    /// [`crate::kernels::Shape::separable_terms`]).
    pub(crate) fn new(method: Method, grid: &Grid, terms: &[(f64, f64, f64)]) -> Option<Self> {
        if method == Method::ExactDiscrete || grid.is_integer_classes() {
            return None;
        }
        let x = &grid.pivots;
        let n = x.len();
        let beyond = grid.beyond();
        let local = |j: usize, k: usize| {
            let v = x[j] + x[k];
            match method {
                Method::FixedPivot => crate::fixed_pivot::split(x, beyond, v).0 as usize == k,
                _ => grid.cell_of(v) == Some(k),
            }
        };
        // v falls as j falls, so once a partner is local all below it are
        let mut far_end: Vec<usize> = (0..n)
            .map(|k| (0..k).rev().find(|&j| local(j, k)).map_or(0, |j| j + 1))
            .collect();
        // nondecreasing, so that the k taking j as a far partner are a
        // suffix (a smaller J_k only moves pairs into the table)
        for k in (0..n.saturating_sub(1)).rev() {
            far_end[k] = far_end[k].min(far_end[k + 1]);
        }
        let mut exponents: Vec<f64> = Vec::new();
        let mut index = |e: f64| match exponents.iter().position(|&f| f == e) {
            Some(i) => i,
            None => {
                exponents.push(e);
                exponents.len() - 1
            }
        };
        let terms: Vec<Term> = terms
            .iter()
            .map(|&(c, a, b)| Term {
                c,
                a: index(a),
                b: index(b),
                a1: index(a + 1.0),
            })
            .collect();
        if exponents.len() > MAX_EXPONENTS {
            return None;
        }
        let powers = exponents
            .iter()
            .map(|&e| x.iter().map(|&xi| xi.powf(e)).collect())
            .collect();
        Some(GeometricBirth {
            method,
            terms,
            powers,
            inv_gap: (0..n)
                .map(|k| 1.0 / (x.get(k + 1).copied().unwrap_or(beyond) - x[k]))
                .collect(),
            beyond,
            far_end,
            pivots: x.clone(),
        })
    }

    /// Row j of the pair table keeps the partners k in j..row_end(j): the
    /// pairs (j, k) for which j is not a far partner of k.
    pub(crate) fn row_ends(&self) -> Vec<u32> {
        let n = self.far_end.len();
        let mut ends = Vec::with_capacity(n);
        let mut k = 0;
        for j in 0..n {
            // the first k with far_end[k] > j
            while k < n && self.far_end[k] <= j {
                k += 1;
            }
            ends.push(k.max(j + 1) as u32);
        }
        ends
    }

    /// Pairs the prefix sums take from the table.
    pub(crate) fn far_pairs(&self) -> usize {
        self.far_end.iter().sum()
    }

    /// d_i = scale Σ_k β(x_i, x_k) |y_k| over all k, by moments.
    pub(crate) fn loss_rates(&self, scale: f64, y: &[f64]) -> Vec<f64> {
        let n = self.pivots.len();
        let mut moments = [0.0; MAX_EXPONENTS];
        for (e, p) in self.powers.iter().enumerate() {
            moments[e] = (0..n).map(|k| p[k] * y[k].abs()).sum();
        }
        (0..n)
            .map(|i| {
                scale
                    * self
                        .terms
                        .iter()
                        .map(|t| t.c * self.powers[t.a][i] * moments[t.b])
                        .sum::<f64>()
            })
            .collect()
    }

    /// Adds the far pairs' deaths and births for the rates
    /// scale · β(x_j, x_k) p_j q_k (j < k): deaths to `dy`, births to `dy`
    /// (fixed pivot) or to each cell's birth count and volume (cell
    /// average, placed by the caller). Returns the volume rate leaving the
    /// grid, m³/s (fixed pivot's share past the last pivot).
    pub(crate) fn add(
        &self,
        scale: f64,
        p: &[f64],
        q: &[f64],
        dy: &mut [f64],
        births: &mut [f64],
        volumes: &mut [f64],
    ) -> f64 {
        let n = self.pivots.len();
        let pw = &self.powers;
        let mut lost = 0.0;
        // ascending k: prefix sums over j < far_end[k]
        let mut prefix = [0.0; MAX_EXPONENTS];
        let mut j = 0;
        for k in 0..n {
            let end = self.far_end[k];
            while j < end {
                for (e, s) in pw.iter().zip(prefix.iter_mut()) {
                    *s += e[j] * p[j];
                }
                j += 1;
            }
            if end == 0 || q[k] == 0.0 {
                continue;
            }
            let (mut r0, mut r1) = (0.0, 0.0);
            for t in &self.terms {
                let xb = pw[t.b][k];
                r0 += t.c * xb * prefix[t.a];
                r1 += t.c * xb * prefix[t.a1];
            }
            let f = scale * q[k];
            let (r0, r1) = (f * r0, f * r1);
            dy[k] -= r0;
            match self.method {
                Method::CellAverage => {
                    births[k] += r0;
                    volumes[k] += r0 * self.pivots[k] + r1;
                }
                _ => {
                    let up = r1 * self.inv_gap[k];
                    dy[k] += r0 - up;
                    if k + 1 < n {
                        dy[k + 1] += up;
                    } else {
                        lost += up * self.beyond;
                    }
                }
            }
        }
        // descending j: suffix sums over the k with far_end[k] > j
        let mut suffix = [0.0; MAX_EXPONENTS];
        let mut k = n;
        for j in (0..n).rev() {
            while k > 0 && self.far_end[k - 1] > j {
                k -= 1;
                for (e, s) in pw.iter().zip(suffix.iter_mut()) {
                    *s += e[k] * q[k];
                }
            }
            if k == n || p[j] == 0.0 {
                continue;
            }
            let d: f64 = self
                .terms
                .iter()
                .map(|t| t.c * pw[t.a][j] * suffix[t.b])
                .sum();
            dy[j] -= scale * p[j] * d;
        }
        lost
    }
}

#[cfg(test)]
mod tests {
    use crate::grid::Grid;
    use crate::kernels::Shape;
    use crate::scheme::{Method, Scheme};

    fn states(n: usize) -> (Vec<f64>, Vec<f64>) {
        // a broad distribution with a negative cell and an empty tail
        let y = (0..=n)
            .map(|k| match k {
                _ if k == n => 0.0,
                3 => -2.0,
                _ if k < 3 * n / 4 => {
                    1e3 * (-(k as f64) / (n as f64 / 5.0)).exp() * (1.0 + 0.3 * (k as f64).sin())
                }
                _ => 0.0,
            })
            .collect();
        let v = (0..=n)
            .map(|k| if k < n { (k as f64 * 0.7).cos() } else { 0.0 })
            .collect();
        (y, v)
    }

    /// The prefix-sum right-hand side, its Jacobian-vector product and its
    /// loss rates against the full pair table's, cell average and fixed
    /// pivot, every separable kernel, on r = 2, √2 and ⁴√2 grids (r = 2
    /// puts cell average's newborns on its cell edges: ties the placement
    /// rules must settle as the table does): equal to 1e-12 of the largest
    /// rate, and the volume balance to round-off.
    #[test]
    fn the_prefix_sum_birth_term_equals_the_pair_table() {
        for (ratio, n) in [(2.0, 40), (2f64.sqrt(), 60), (2f64.powf(0.25), 120)] {
            let grid = Grid::geometric(n, ratio, 1e-9).unwrap();
            let (y, v) = states(n);
            for method in [Method::CellAverage, Method::FixedPivot] {
                for shape in [
                    Shape::Constant,
                    Shape::Sum,
                    Shape::Product,
                    Shape::Brownian,
                    Shape::Shear,
                    Shape::Sastry,
                ] {
                    let what = format!("{method:?} {shape:?} r = {ratio:.4}");
                    let table =
                        Scheme::with_fast_birth(method, grid.clone(), shape, false).unwrap();
                    let fast = Scheme::with_fast_birth(method, grid.clone(), shape, true).unwrap();
                    assert!(fast.is_banded() && !table.is_banded(), "{what}");
                    assert!(
                        fast.pairs() * 4 < table.pairs(),
                        "{what}: {} pairs",
                        fast.pairs()
                    );
                    let scale = 1e-3 / shape.eval(1e-9, 1e-9);
                    let mut work = vec![0.0; table.jvp_work_len()];
                    let (mut a, mut b) = (vec![0.0; n + 1], vec![0.0; n + 1]);
                    let d = table.loss_rates(scale, &y);
                    let e = fast.loss_rates(scale, &y);
                    for i in 0..n {
                        assert!((d[i] - e[i]).abs() <= 1e-12 * d[i], "{what} loss rate {i}");
                    }
                    let gross = d
                        .iter()
                        .zip(&y)
                        .map(|(d, n)| (d * n).abs())
                        .fold(0.0, f64::max);
                    table.eval(scale, &y, &mut a, &mut work);
                    fast.eval(scale, &y, &mut b, &mut work);
                    for k in 0..n {
                        assert!(
                            (a[k] - b[k]).abs() <= 1e-12 * gross,
                            "{what} cell {k}: {} against {}",
                            b[k],
                            a[k]
                        );
                    }
                    // volume (in V0) that left the grid
                    assert!(
                        (a[n] - b[n]).abs() <= 1e-12 * gross * n as f64,
                        "{what} lost"
                    );
                    // what the deaths remove is given back, on the grid or off it
                    let x = &grid.pivots;
                    let net: f64 = (0..n).map(|k| b[k] * x[k]).sum::<f64>() + b[n] * grid.v0_m3;
                    let flux: f64 = (0..n).map(|k| d[k] * y[k].abs() * x[k]).sum();
                    assert!(
                        net.abs() < 1e-13 * flux,
                        "{what}: volume rate {net:e} of {flux:e}"
                    );
                    table.jvp(scale, &y, &v, &mut a, &mut work);
                    fast.jvp(scale, &y, &v, &mut b, &mut work);
                    let size = a[..n].iter().map(|x| x.abs()).fold(0.0, f64::max);
                    for k in 0..n {
                        assert!(
                            (a[k] - b[k]).abs() <= 1e-11 * size,
                            "{what} J·v {k}: {} against {}",
                            b[k],
                            a[k]
                        );
                    }
                    // the lost volume's derivative is a small difference of
                    // the gross volume flux along v (in V0)
                    let dv = table.loss_rates(scale, &v);
                    let volume: f64 = (0..n)
                        .map(|k| (d[k] * v[k].abs() + dv[k] * y[k].abs()) * x[k])
                        .sum::<f64>()
                        / grid.v0_m3;
                    assert!(
                        (a[n] - b[n]).abs() <= 1e-12 * volume,
                        "{what} J·v lost: {} against {} ({:e} of the flux)",
                        b[n],
                        a[n],
                        (a[n] - b[n]).abs() / volume
                    );
                }
            }
        }
    }

    /// Kernels that are not sums of products keep the full table.
    #[test]
    fn other_kernels_keep_the_pair_table() {
        let grid = Grid::geometric(40, 2f64.sqrt(), 1e-9).unwrap();
        for shape in [
            Shape::Eke,
            Shape::Kapur {
                a: 0.7105,
                b: 0.062,
            },
        ] {
            let s =
                Scheme::with_fast_birth(Method::CellAverage, grid.clone(), shape, true).unwrap();
            assert!(!s.is_banded() && s.pairs() == 40 * 41 / 2, "{shape:?}");
        }
    }
}
