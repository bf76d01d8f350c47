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
//! On a geometric grid with a separable kernel (from [`BANDED_FROM`]
//! cells), cell average and fixed pivot keep only the pairs near the
//! diagonal in the table and take the rest by prefix sums
//! ([`crate::geometric_birth`]); the exact discrete method on a uniform
//! grid takes its births by FFT from [`FFT_FROM`] cells
//! ([`crate::fast_birth`]).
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
    /// The efficiency's size exponent α: each pair's weight is multiplied
    /// by ((x_j + x_k)/V0)^−α ([`Scheme::with_size_exponent`]); 0: none.
    pub size_exponent: f64,
    /// The shear kernel's power b: each pair's weight is multiplied by
    /// ((x_j^⅓ + x_k^⅓)/V0^⅓)^(b − 3) ([`Scheme::with_exponents`]); 3: none.
    pub collision_exponent: f64,
    /// Class pairs' efficiencies over the size law's: each listed pair's
    /// weight is multiplied by its factor ([`Scheme::with_kernel`]);
    /// empty: none.
    pub pair_factors: Vec<schemas::messages::PairFactor>,
    pub(crate) j: Vec<u32>,
    pub(crate) k: Vec<u32>,
    pub(crate) w: Vec<f64>,
    /// x_j + x_k, m³.
    pub(crate) v: Vec<f64>,
    /// Exact / FP: lower pivot of the newborn; CA: its cell. OUT: off the grid.
    pub(crate) dest: Vec<u32>,
    /// FP: fraction to `dest` (the rest to dest + 1, off the grid past the last pivot). Exact: 1.
    pub(crate) frac: Vec<f64>,
    /// Row j of the table holds the pairs (j, k) for k in j..row_end[j]
    /// (all k ≥ j, except where the prefix sums take the far pairs).
    row_end: Vec<u32>,
    /// CA and FP on a geometric grid with a separable kernel from
    /// [`BANDED_FROM`] cells: the far pairs by prefix sums.
    banded: Option<std::sync::Arc<crate::geometric_birth::GeometricBirth>>,
    /// Exact discrete with a separable kernel on [`FFT_FROM`] cells or
    /// more: the right-hand side by FFT, and no pair table.
    fast: Option<std::sync::Arc<crate::fast_birth::FastBirth>>,
}

/// From this many cells the exact discrete method with a separable
/// kernel (constant, sum, product, shear) computes its births by FFT
/// ([`crate::fast_birth`]): the crossover measured by `macro-pbe bench`.
pub const FFT_FROM: usize = 128;

/// From this many cells cell average and fixed pivot on a geometric grid
/// with a separable kernel take the far pairs' births by prefix sums
/// ([`crate::geometric_birth`]): the crossover measured by `macro-pbe bench`.
pub const BANDED_FROM: usize = 32;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "the exact discrete method needs a uniform grid (pivots k·V0); use cell-average or fixed-pivot on a geometric grid"
)]
pub struct NeedsUniformGrid;

impl Scheme {
    pub fn new(method: Method, grid: Grid, shape: Shape) -> Result<Self, NeedsUniformGrid> {
        let from = if method == Method::ExactDiscrete {
            FFT_FROM
        } else {
            BANDED_FROM
        };
        let fast = grid.cells() >= from;
        Self::with_fast_birth(method, grid, shape, fast)
    }

    /// As [`Scheme::new`], with a fast birth term (by FFT, or by prefix
    /// sums on a geometric grid) used whenever it applies (`fast`) or never.
    pub fn with_fast_birth(
        method: Method,
        grid: Grid,
        shape: Shape,
        fast: bool,
    ) -> Result<Self, NeedsUniformGrid> {
        if method == Method::ExactDiscrete && !grid.is_integer_classes() {
            return Err(NeedsUniformGrid);
        }
        let n = grid.cells();
        let banded = shape
            .separable_terms()
            .filter(|_| fast)
            .and_then(|terms| crate::geometric_birth::GeometricBirth::new(method, &grid, &terms));
        let row_end = match &banded {
            Some(b) => b.row_ends(),
            None => vec![n as u32; n],
        };
        let fast = (fast && method == Method::ExactDiscrete)
            .then(|| crate::fast_birth::FastBirth::new(shape, n, grid.v0_m3))
            .flatten()
            .map(std::sync::Arc::new);
        let pairs = match (&fast, &banded) {
            (Some(_), _) => 0,
            (None, Some(b)) => n * (n + 1) / 2 - b.far_pairs(),
            (None, None) => n * (n + 1) / 2,
        };
        let mut s = Scheme {
            method,
            shape,
            size_exponent: 0.0,
            collision_exponent: schemas::messages::SHEAR_POWER,
            pair_factors: Vec::new(),
            j: Vec::with_capacity(pairs),
            k: Vec::with_capacity(pairs),
            w: Vec::with_capacity(pairs),
            v: Vec::with_capacity(pairs),
            dest: Vec::with_capacity(pairs),
            frac: Vec::with_capacity(pairs),
            grid,
            fast,
            row_end,
            banded: banded.map(std::sync::Arc::new),
        };
        if s.fast.is_some() {
            return Ok(s);
        }
        let x = s.grid.pivots.clone();
        for j in 0..n {
            for k in j..s.row_end[j] as usize {
                let v = x[j] + x[k];
                let weight = if j == k { 0.5 } else { 1.0 };
                let (dest, frac) = match method {
                    Method::ExactDiscrete => {
                        // pivots are (i+1)·V0, so x_j + x_k is pivot j + k + 1
                        let i = j + k + 1;
                        if i < n { (i as u32, 1.0) } else { (OUT, 0.0) }
                    }
                    Method::FixedPivot => crate::fixed_pivot::split(&x, s.grid.beyond(), v),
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

    /// The kernel shape(x, y) · ((x + y)/V0)^−α: an aggregation efficiency
    /// falling (α > 0) with the merged volume, as the coupler fits it
    /// (`coupler.k0_size = "power-law"`). Not separable, so the pair table
    /// holds every pair (no FFT, no prefix sums); α = 0 is [`Scheme::new`].
    pub fn with_size_exponent(
        method: Method,
        grid: Grid,
        shape: Shape,
        alpha: f64,
    ) -> Result<Self, NeedsUniformGrid> {
        Self::with_exponents(method, grid, shape, alpha, schemas::messages::SHEAR_POWER)
    }

    /// [`Scheme::with_size_exponent`] with the shear kernel's power b too:
    /// shape(x, y) · ((x + y)/V0)^−α · ((x^⅓ + y^⅓)/V0^⅓)^(b − 3), the
    /// coupler's power collision kernel a (x^⅓ + y^⅓)^b for the shear
    /// shape (`coupler.collision_kernel = "power"`). Not separable, so the
    /// pair table holds every pair; α = 0 with b = 3 is [`Scheme::new`].
    pub fn with_exponents(
        method: Method,
        grid: Grid,
        shape: Shape,
        alpha: f64,
        b: f64,
    ) -> Result<Self, NeedsUniformGrid> {
        Self::with_kernel(method, grid, shape, alpha, b, &[])
    }

    /// [`Scheme::with_exponents`] with each class pair's efficiency over
    /// the size law's (`coupler.k0_size = "per-pair"`): the weight of a
    /// pair of cells whose pivots are the classes i and j (i V0 and j V0,
    /// every cell of a uniform grid) is multiplied by the factor listed
    /// for (i, j); every other pair keeps the law (factor 1), as do cells
    /// of a geometric grid between classes. No factors, α = 0 and b = 3
    /// is [`Scheme::new`].
    pub fn with_kernel(
        method: Method,
        grid: Grid,
        shape: Shape,
        alpha: f64,
        b: f64,
        factors: &[schemas::messages::PairFactor],
    ) -> Result<Self, NeedsUniformGrid> {
        if alpha == 0.0 && b == schemas::messages::SHEAR_POWER && factors.is_empty() {
            return Self::new(method, grid, shape);
        }
        let mut s = Self::with_fast_birth(method, grid, shape, false)?;
        let v0 = s.grid.v0_m3;
        let c0 = v0.cbrt();
        for (n, (w, v)) in s.w.iter_mut().zip(&s.v).enumerate() {
            *w *= (v / v0).powf(-alpha);
            if b != schemas::messages::SHEAR_POWER {
                let (xj, xk) = (
                    s.grid.pivots[s.j[n] as usize],
                    s.grid.pivots[s.k[n] as usize],
                );
                *w *= ((xj.cbrt() + xk.cbrt()) / c0).powf(b - schemas::messages::SHEAR_POWER);
            }
        }
        if !factors.is_empty() {
            // each cell's class, where its pivot is one
            let class: Vec<Option<u32>> = s
                .grid
                .pivots
                .iter()
                .map(|&x| {
                    let c = (x / v0).round();
                    ((x / v0 - c).abs() <= 1e-9 * c && c >= 1.0).then_some(c as u32)
                })
                .collect();
            let of: std::collections::HashMap<(u32, u32), f64> = factors
                .iter()
                .map(|f| ((f.i.min(f.j), f.i.max(f.j)), f.factor))
                .collect();
            for n in 0..s.w.len() {
                let (cj, ck) = (class[s.j[n] as usize], class[s.k[n] as usize]);
                if let (Some(a), Some(b)) = (cj, ck)
                    && let Some(f) = of.get(&(a.min(b), a.max(b)))
                {
                    s.w[n] *= f;
                }
            }
        }
        s.size_exponent = alpha;
        s.collision_exponent = b;
        s.pair_factors = factors.to_vec();
        Ok(s)
    }

    pub fn cells(&self) -> usize {
        self.grid.cells()
    }

    /// State length: the cells' numbers, then the volume lost / V0.
    pub fn state_len(&self) -> usize {
        self.cells() + 1
    }

    /// Pairs in the table (none when the right-hand side is by FFT).
    pub fn pairs(&self) -> usize {
        self.w.len()
    }

    /// Whether the right-hand side is by FFT ([`crate::fast_birth`]).
    pub fn is_fft(&self) -> bool {
        self.fast.is_some()
    }

    /// Whether the far pairs' births are by prefix sums
    /// ([`crate::geometric_birth`]).
    pub fn is_banded(&self) -> bool {
        self.banded.is_some()
    }

    /// d_i = scale Σ_k β(x_i, x_k) |y_k|, each cell's loss-rate coefficient.
    pub fn loss_rates(&self, scale: f64, y: &[f64]) -> Vec<f64> {
        if let Some(fast) = &self.fast {
            return fast.loss_rates(scale, y);
        }
        if let Some(banded) = &self.banded {
            return banded.loss_rates(scale, y);
        }
        let mut d = vec![0.0; self.cells()];
        for p in 0..self.pairs() {
            let (j, k) = (self.j[p] as usize, self.k[p] as usize);
            let c = scale * self.w[p];
            d[j] += c * y[k].abs();
            d[k] += c * y[j].abs();
        }
        d
    }

    /// dy/dt at state `y` with rate constants β_jk = scale · shape(x_j, x_k).
    /// `work` must have 2 · cells entries (CA's birth count and volume).
    pub fn eval(&self, scale: f64, y: &[f64], dy: &mut [f64], work: &mut [f64]) {
        let n = self.cells();
        dy.fill(0.0);
        if scale == 0.0 {
            return;
        }
        if let Some(fast) = &self.fast {
            return fast.eval(scale, y, dy);
        }
        let (births, volumes) = work[..2 * n].split_at_mut(n);
        let mut lost = self.sweep(
            |j| Some(scale * y[j]).filter(|&a| a != 0.0),
            |a, k, w| a * w * y[k],
            dy,
            births,
            volumes,
        );
        if let Some(banded) = &self.banded {
            lost += banded.add(scale, y, y, dy, births, volumes);
        }
        if self.method == Method::CellAverage {
            lost += crate::cell_average::distribute(&self.grid, births, volumes, dy);
        }
        dy[n] = lost * (1.0 / self.grid.v0_m3);
    }

    /// Entries of `work` that [`Scheme::jvp`] needs.
    pub fn jvp_work_len(&self) -> usize {
        5 * self.cells() + 1
    }

    /// Passes over the pair table one [`Scheme::jvp`] makes (cell average
    /// needs the state's own births to choose each cell's partners).
    pub fn jvp_passes(&self) -> u64 {
        if self.method == Method::CellAverage {
            2
        } else {
            1
        }
    }

    /// The exact Jacobian-vector product J(y)·v of [`Scheme::eval`]: each
    /// pair's rate scale · w N_j N_k is bilinear, so its derivative along v
    /// is scale · w (N_j v_k + v_j N_k), placed as the rate is; cell
    /// average's placement is linear in each cell's birth count and volume
    /// once the state has chosen the partner pivots
    /// ([`crate::cell_average::distribute_linearised`]). `work` must have
    /// [`Scheme::jvp_work_len`] entries.
    pub fn jvp(&self, scale: f64, y: &[f64], v: &[f64], out: &mut [f64], work: &mut [f64]) {
        let n = self.cells();
        out.fill(0.0);
        if scale == 0.0 {
            return;
        }
        if let Some(fast) = &self.fast {
            return fast.jvp(scale, y, v, out);
        }
        let (base, rest) = work.split_at_mut(2 * n);
        let (births, volumes) = base.split_at_mut(n);
        let (delta, scratch) = rest.split_at_mut(2 * n);
        let (dbirths, dvolumes) = delta.split_at_mut(n);
        let mut lost = self.sweep(
            |j| {
                let (a, b) = (scale * y[j], scale * v[j]);
                (a != 0.0 || b != 0.0).then_some((a, b))
            },
            |(a, b), k, w| w * (a * v[k] + b * y[k]),
            out,
            dbirths,
            dvolumes,
        );
        if let Some(banded) = &self.banded {
            lost += banded.add(scale, y, v, out, dbirths, dvolumes);
            lost += banded.add(scale, v, y, out, dbirths, dvolumes);
        }
        if self.method == Method::CellAverage {
            self.sweep(
                |j| Some(scale * y[j]).filter(|&a| a != 0.0),
                |a, k, w| a * w * y[k],
                &mut scratch[..n + 1],
                births,
                volumes,
            );
            if let Some(banded) = &self.banded {
                banded.add(scale, y, y, &mut scratch[..n + 1], births, volumes);
            }
            lost += crate::cell_average::distribute_linearised(
                &self.grid, births, volumes, dbirths, dvolumes, out,
            );
        }
        out[n] = lost * (1.0 / self.grid.v0_m3);
    }

    /// One pass over the pair table: each pair's rate `rate(row(j), k, w_jk)`
    /// is a death in j and in k and a birth placed by the method (CA's
    /// births summed into `births` and `volumes`, placed by the caller).
    /// Returns the volume rate leaving the grid, m³/s. Rows whose `row` is
    /// `None` (empty cells, most of a grid early on) are skipped; the table
    /// is row-major (j, then k ≥ j), so row j's deaths accumulate in a
    /// register.
    #[inline(always)]
    fn sweep<R: Copy>(
        &self,
        row: impl Fn(usize) -> Option<R>,
        rate: impl Fn(R, usize, f64) -> f64,
        dy: &mut [f64],
        births: &mut [f64],
        volumes: &mut [f64],
    ) -> f64 {
        let n = self.cells();
        let beyond = self.grid.beyond();
        let mut lost = 0.0;
        if self.method == Method::CellAverage {
            births.fill(0.0);
            volumes.fill(0.0);
        }
        let mut p = 0;
        for j in 0..n {
            let end = self.row_end[j] as usize;
            let Some(a) = row(j) else {
                p += end - j;
                continue;
            };
            let mut dj = 0.0;
            for k in j..end {
                let r = rate(a, k, self.w[p]);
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
                        if (d as usize) + 1 < n {
                            dy[d as usize + 1] += r * (1.0 - f);
                        } else {
                            lost += r * (1.0 - f) * beyond;
                        }
                    }
                }
                p += 1;
            }
            dy[j] -= dj;
        }
        lost
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The right-hand side is quadratic in the state (cell average's
    /// placement piecewise linear, its pieces fixed by the state), so a
    /// central difference f(y + h v) − f(y − h v) = 2h J(y) v holds to
    /// round-off: the Jacobian-vector product must equal it to 1e-9 of
    /// the products' size, for every method, with states that hold
    /// negative numbers.
    #[test]
    fn the_jacobian_vector_product_is_exact() {
        let mut seed = 12345u64;
        let mut rnd = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for (method, grid) in [
            (Method::ExactDiscrete, Grid::uniform(30, 1e-9).unwrap()),
            (
                Method::FixedPivot,
                Grid::geometric(25, 2f64.sqrt(), 1e-9).unwrap(),
            ),
            (
                Method::CellAverage,
                Grid::geometric(25, 2f64.sqrt(), 1e-9).unwrap(),
            ),
            (Method::CellAverage, Grid::uniform(30, 1e-9).unwrap()),
        ] {
            let n = grid.cells();
            let scheme = Scheme::new(method, grid, Shape::Shear).unwrap();
            for trial in 0..5 {
                let y: Vec<f64> = (0..=n)
                    .map(|i| {
                        if i == n {
                            0.0
                        } else {
                            1e3 * rnd() - if trial > 2 { 50.0 } else { 0.0 }
                        }
                    })
                    .collect();
                let v: Vec<f64> = (0..=n).map(|_| rnd() - 0.5).collect();
                let mut jv = vec![0.0; n + 1];
                let mut work = vec![0.0; scheme.jvp_work_len()];
                scheme.jvp(1e-3, &y, &v, &mut jv, &mut work);
                // exact for a quadratic whatever h: a large one keeps
                // the difference clear of cancellation
                let h = 0.1;
                let mut at = |sign: f64| {
                    let z: Vec<f64> = y.iter().zip(&v).map(|(a, b)| a + sign * h * b).collect();
                    let mut f = vec![0.0; n + 1];
                    scheme.eval(1e-3, &z, &mut f, &mut work);
                    f
                };
                let (plus, minus) = (at(1.0), at(-1.0));
                // the cells' numbers, and the lost volume (in V0) apart
                let size = jv[..n].iter().map(|a| a.abs()).fold(0.0, f64::max);
                for i in 0..=n {
                    let fd = (plus[i] - minus[i]) / (2.0 * h);
                    let scale = if i < n { size } else { jv[n].abs() };
                    assert!(
                        (fd - jv[i]).abs() <= 1e-9 * scale,
                        "{method:?} trial {trial} component {i}: J·v {} against central difference {fd}",
                        jv[i]
                    );
                }
            }
        }
    }

    /// A size law multiplies each pair's rate by its merged volume's
    /// (i + j)^−α, in every method: the right-hand side of monomers and
    /// dimers against the hand-written one, volume kept, and α = 0 the
    /// plain scheme to the last bit.
    /// Two occupied classes, N1 = 300 and N2 = 120, at rate scale 1e-3.
    const TWO: (f64, f64, f64) = (300.0, 120.0, 1e-3);

    /// dN1..dN4 of [`TWO`] under the pair kernel `beta(i, j)` (classes in
    /// V0), by hand: exact discrete, dN1 = −s(β11 N1² + β12 N1 N2), dN2 =
    /// ½ s β11 N1² − s(β12 N1 N2 + β22 N2²), dN3 = s β12 N1 N2, dN4 =
    /// ½ s β22 N2².
    fn two_class_rates(beta: impl Fn(f64, f64) -> f64) -> [f64; 4] {
        let (n1, n2, scale) = TWO;
        let (b11, b12, b22) = (beta(1.0, 1.0), beta(1.0, 2.0), beta(2.0, 2.0));
        [
            -scale * (b11 * n1 * n1 + b12 * n1 * n2),
            0.5 * scale * b11 * n1 * n1 - scale * (b12 * n1 * n2 + b22 * n2 * n2),
            scale * b12 * n1 * n2,
            0.5 * scale * b22 * n2 * n2,
        ]
    }

    /// The state of [`TWO`] on `s`'s grid, and `s`'s rates there.
    fn two_class_eval(s: &Scheme) -> (Vec<f64>, Vec<f64>) {
        let (n1, n2, scale) = TWO;
        let n = s.cells();
        let mut y = vec![0.0; n + 1];
        (y[0], y[1]) = (n1, n2);
        let mut dy = vec![0.0; n + 1];
        let mut work = vec![0.0; 2 * n];
        s.eval(scale, &y, &mut dy, &mut work);
        (y, dy)
    }

    /// `dy` is `want` in its first classes, each to 1e-12 of itself.
    fn assert_rates(method: Method, dy: &[f64], want: &[f64; 4]) {
        for (k, w) in want.iter().enumerate() {
            assert!(
                (dy[k] - w).abs() <= 1e-12 * w.abs(),
                "{method:?}: class {}: {} against {w}",
                k + 1,
                dy[k]
            );
        }
    }

    #[test]
    fn the_collision_exponent_weighs_each_pair_by_its_power() {
        // the power kernel a (i^⅓ + j^⅓)^b against V0 (i^⅓ + j^⅓)³, with a
        // size law on top: the rates of two classes by hand
        let v0 = 1e-9;
        let (alpha, b) = (0.7, 2.3);
        let want =
            two_class_rates(|i, j| v0 * (i.cbrt() + j.cbrt()).powf(b) * (i + j).powf(-alpha));
        for method in [
            Method::ExactDiscrete,
            Method::FixedPivot,
            Method::CellAverage,
        ] {
            let grid = Grid::uniform(200, v0).unwrap();
            let s = Scheme::with_exponents(method, grid.clone(), Shape::Shear, alpha, b).unwrap();
            assert_eq!((s.size_exponent, s.collision_exponent), (alpha, b));
            let (_, dy) = two_class_eval(&s);
            assert_rates(method, &dy, &want);
            // b = 3 is the size law alone
            let three =
                Scheme::with_exponents(method, grid.clone(), Shape::Shear, alpha, 3.0).unwrap();
            let law = Scheme::with_size_exponent(method, grid, Shape::Shear, alpha).unwrap();
            assert_eq!(
                two_class_eval(&three).1,
                two_class_eval(&law).1,
                "{method:?}"
            );
        }
    }

    /// Per-pair factors multiply their pairs' rates and no other's, in
    /// every method: monomers and dimers by hand with β11 ×2.5 and β12
    /// ×0.4 (β22 unlisted: the law), on top of a size law; listing a pair
    /// the other way round (2, 1) is the same pair.
    #[test]
    fn pair_factors_weigh_their_pairs_alone() {
        use schemas::messages::PairFactor;
        let v0 = 1e-9;
        let alpha = 1.2;
        let f = |i: f64, j: f64| match (i as u32, j as u32) {
            (1, 1) => 2.5,
            (1, 2) | (2, 1) => 0.4,
            _ => 1.0,
        };
        let want = two_class_rates(|i, j| {
            Shape::Shear.eval(i * v0, j * v0) * (i + j).powf(-alpha) * f(i, j)
        });
        let factors = [
            PairFactor {
                i: 1,
                j: 1,
                factor: 2.5,
            },
            PairFactor {
                i: 2,
                j: 1,
                factor: 0.4,
            },
            PairFactor {
                i: 7,
                j: 9,
                factor: 3.0,
            },
        ];
        for method in [
            Method::ExactDiscrete,
            Method::FixedPivot,
            Method::CellAverage,
        ] {
            let grid = Grid::uniform(200, v0).unwrap();
            let s = Scheme::with_kernel(method, grid, Shape::Shear, alpha, 3.0, &factors).unwrap();
            assert_eq!(s.pair_factors, factors.to_vec());
            let (_, dy) = two_class_eval(&s);
            assert_rates(method, &dy, &want);
        }
    }

    #[test]
    fn the_size_exponent_weighs_each_pair_by_its_merged_volume() {
        let v0 = 1e-9;
        let alpha = 1.6;
        let (n1, _, scale) = TWO;
        let beta = |i: f64, j: f64| Shape::Shear.eval(i * v0, j * v0) * (i + j).powf(-alpha);
        let want = two_class_rates(beta);
        let b11 = beta(1.0, 1.0);
        for method in [
            Method::ExactDiscrete,
            Method::FixedPivot,
            Method::CellAverage,
        ] {
            let grid = Grid::uniform(200, v0).unwrap();
            let n = grid.cells();
            let s = Scheme::with_size_exponent(method, grid.clone(), Shape::Shear, alpha).unwrap();
            assert!(
                !s.is_fft() && !s.is_banded(),
                "{method:?}: every pair in the table"
            );
            let (_, dy) = two_class_eval(&s);
            assert_rates(method, &dy, &want);
            let volume: f64 = dy[..n]
                .iter()
                .enumerate()
                .map(|(k, d)| (k + 1) as f64 * d)
                .sum();
            assert!(
                volume.abs() < 1e-12 * scale * b11 * n1 * n1,
                "{method:?}: volume {volume}"
            );
            // α = 0 is the plain scheme (FFT past 128 cells and all)
            let plain = Scheme::new(method, grid.clone(), Shape::Shear).unwrap();
            let zero = Scheme::with_size_exponent(method, grid, Shape::Shear, 0.0).unwrap();
            assert_eq!(
                two_class_eval(&plain).1,
                two_class_eval(&zero).1,
                "{method:?}"
            );
        }
    }
}
