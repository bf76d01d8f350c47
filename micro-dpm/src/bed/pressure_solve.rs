//! The pressure-correction linear system: a symmetric positive definite
//! matrix on the nx × ny × nz cell grid, five-point when ny = 1 (the
//! pseudo-3D bed's 2D gas) and seven-point in 3D, solved by conjugate
//! gradients with an incomplete-Cholesky preconditioner (ICCG, the
//! study's solver [docs/model.md §2.1]), in its modified form MIC(0): on the
//! beds' grids it needs 24–26 iterations per step where IC(0) needed
//! 43–46.
//!
//! Why a hand-written ICCG and not a library: the matrix changes every flow
//! step (porosity and drag enter its coefficients), so a direct sparse
//! Cholesky (nalgebra-sparse) would refactor each step at O(n·nx²) in 2D
//! and O(n·(nx ny)²) in 3D, while the correction is small and ICCG needs a
//! few tens of iterations of O(n). IC(0) of a five- or seven-point matrix
//! is a diagonal recurrence of a few lines; the tests check it against a
//! dense Cholesky solve.

/// A · p = b with A = diag − the couplings with the neighbour cells; cells
/// are numbered c = (k ny + j) nx + i. `west[c]` is the coupling of cell c
/// with its x− neighbour (0 on the wall), `back[c]` with its y− neighbour
/// and `south[c]` with its z− neighbour; the x+, y+, z+ couplings are
/// their transposes.
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone)]
pub struct PressureMatrix {
    pub nx: usize,
    pub ny: usize,
    pub nz: usize,
    pub diag: Vec<f64>,
    pub west: Vec<f64>,
    pub back: Vec<f64>,
    pub south: Vec<f64>,
}

/// The share of the dropped fill-in that the modified incomplete Cholesky
/// puts back on the pivots (0: IC(0); 1: MIC(0); a little below 1 is the
/// usual safe choice).
const MIC_TAU: f64 = 0.97;

/// Why a solve failed.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveFailure {
    pub iterations: usize,
    pub relative_residual: f64,
    /// Cell with the largest residual.
    pub worst_cell: usize,
}

impl PressureMatrix {
    pub fn new(nx: usize, ny: usize, nz: usize) -> Self {
        let n = nx * ny * nz;
        PressureMatrix {
            nx,
            ny,
            nz,
            diag: vec![0.0; n],
            west: vec![0.0; n],
            back: vec![0.0; n],
            south: vec![0.0; n],
        }
    }

    /// The rows of cells along x: (first cell, has a y− neighbour, has a
    /// y+ neighbour), so that no loop needs index arithmetic per cell.
    fn rows(&self) -> impl DoubleEndedIterator<Item = (usize, bool, bool)> + use<> {
        let (nx, ny) = (self.nx, self.ny);
        (0..ny * self.nz).map(move |r| (r * nx, r % ny > 0, r % ny + 1 < ny))
    }

    /// y = A x
    pub fn apply(&self, x: &[f64], y: &mut [f64]) {
        let (nx, n) = (self.nx, x.len());
        let plane = nx * self.ny;
        for (row, has_back, has_front) in self.rows() {
            for c in row..row + nx {
                let mut v = self.diag[c] * x[c];
                if c > row {
                    v -= self.west[c] * x[c - 1];
                }
                if c + 1 < row + nx {
                    v -= self.west[c + 1] * x[c + 1];
                }
                if c >= plane {
                    v -= self.south[c] * x[c - plane];
                }
                if c + plane < n {
                    v -= self.south[c + plane] * x[c + plane];
                }
                if has_back {
                    v -= self.back[c] * x[c - nx];
                }
                if has_front {
                    v -= self.back[c + nx] * x[c + nx];
                }
                y[c] = v;
            }
        }
    }

    /// The pivots d of L D Lᵀ with L's off-diagonals those of A: IC(0)
    /// when `tau` = 0; modified IC (MIC(0), Gustafsson) when `tau` > 0,
    /// which also takes `tau` times the fill-in IC(0) drops off the pivot,
    /// keeping the row sums of A, and needs about half the iterations on
    /// a Poisson-like matrix. A pivot below a quarter of A's diagonal
    /// (never for IC(0) of an M-matrix) falls back to the diagonal.
    fn pivots(&self, tau: f64) -> Vec<f64> {
        let (nx, n) = (self.nx, self.diag.len());
        let plane = nx * self.ny;
        let mut d = vec![0.0; n];
        for (row, has_back, has_front) in self.rows() {
            for c in row..row + nx {
                let has_east = c + 1 < row + nx;
                let mut v = self.diag[c];
                // the lower neighbour k, its coupling l with c, and the
                // sum of its other upper couplings (what IC(0) drops)
                let mut take = |k: usize, l: f64, others: f64| {
                    v -= l * (l + tau * others) / d[k];
                };
                if c > row {
                    let k = c - 1;
                    let up = if has_front { self.back[k + nx] } else { 0.0 }
                        + if k + plane < n {
                            self.south[k + plane]
                        } else {
                            0.0
                        };
                    take(k, self.west[c], up);
                }
                if has_back {
                    let k = c - nx;
                    let up = if has_east { self.west[k + 1] } else { 0.0 }
                        + if k + plane < n {
                            self.south[k + plane]
                        } else {
                            0.0
                        };
                    take(k, self.back[c], up);
                }
                if c >= plane {
                    let k = c - plane;
                    let up = if has_east { self.west[k + 1] } else { 0.0 }
                        + if has_front { self.back[k + nx] } else { 0.0 };
                    take(k, self.south[c], up);
                }
                d[c] = if v > 0.25 * self.diag[c] {
                    v
                } else {
                    self.diag[c]
                };
            }
        }
        d
    }

    /// z = (L D Lᵀ)⁻¹ r with L = D − lower couplings, scaled; `inv_d` holds
    /// the pivots' reciprocals.
    fn precondition(&self, d: &[f64], inv_d: &[f64], r: &[f64], z: &mut [f64]) {
        let nx = self.nx;
        let n = r.len();
        let plane = nx * self.ny;
        // forward: (D + L) y = r
        for (row, has_back, _) in self.rows() {
            for c in row..row + nx {
                let mut v = r[c];
                if c > row {
                    v += self.west[c] * z[c - 1];
                }
                if c >= plane {
                    v += self.south[c] * z[c - plane];
                }
                if has_back {
                    v += self.back[c] * z[c - nx];
                }
                z[c] = v * inv_d[c];
            }
        }
        // backward: (D + Lᵀ) x = D y
        for (row, _, has_front) in self.rows().rev() {
            for c in (row..row + nx).rev() {
                let mut v = z[c] * d[c];
                if c + 1 < row + nx {
                    v += self.west[c + 1] * z[c + 1];
                }
                if c + plane < n {
                    v += self.south[c + plane] * z[c + plane];
                }
                if has_front {
                    v += self.back[c + nx] * z[c + nx];
                }
                z[c] = v * inv_d[c];
            }
        }
    }

    /// Solves A x = b from the initial guess in `x` to ‖r‖ ≤ rtol ‖b‖ (or
    /// ‖r‖ ≤ atol). Returns the iterations used.
    pub fn solve(
        &self,
        b: &[f64],
        x: &mut [f64],
        rtol: f64,
        atol: f64,
        max_iterations: usize,
    ) -> Result<usize, SolveFailure> {
        let n = b.len();
        let d = self.pivots(MIC_TAU);
        let inv_d: Vec<f64> = d.iter().map(|d| 1.0 / d).collect();
        let mut r = vec![0.0; n];
        self.apply(x, &mut r);
        for c in 0..n {
            r[c] = b[c] - r[c];
        }
        let bnorm = norm(b).max(f64::MIN_POSITIVE);
        let goal = (rtol * bnorm).max(atol);
        let mut z = vec![0.0; n];
        self.precondition(&d, &inv_d, &r, &mut z);
        let mut p = z.clone();
        let mut rz = dot(&r, &z);
        let mut q = vec![0.0; n];
        for it in 0..=max_iterations {
            let rn = norm(&r);
            if !rn.is_finite() {
                break;
            }
            if rn <= goal {
                return Ok(it);
            }
            if it == max_iterations {
                break;
            }
            self.apply(&p, &mut q);
            let alpha = rz / dot(&p, &q);
            for c in 0..n {
                x[c] += alpha * p[c];
                r[c] -= alpha * q[c];
            }
            self.precondition(&d, &inv_d, &r, &mut z);
            let rz_new = dot(&r, &z);
            let beta = rz_new / rz;
            rz = rz_new;
            for c in 0..n {
                p[c] = z[c] + beta * p[c];
            }
        }
        let worst_cell = (0..n)
            .max_by(|&a, &b| r[a].abs().total_cmp(&r[b].abs()))
            .unwrap_or(0);
        Err(SolveFailure {
            iterations: max_iterations,
            relative_residual: norm(&r) / bnorm,
            worst_cell,
        })
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;

    fn random_system(nx: usize, ny: usize, nz: usize, seed: u64) -> PressureMatrix {
        let mut rng = Pcg64::seed_from_u64(seed);
        let mut a = PressureMatrix::new(nx, ny, nz);
        let (n, plane) = (nx * ny * nz, nx * ny);
        let (i_of, j_of) = (|c: usize| c % nx, |c: usize| (c / nx) % ny);
        for c in 0..n {
            if i_of(c) > 0 {
                a.west[c] = rng.random_range(0.1..10.0);
            }
            if j_of(c) > 0 {
                a.back[c] = rng.random_range(0.1..10.0);
            }
            if c >= plane {
                a.south[c] = rng.random_range(0.1..10.0);
            }
        }
        for c in 0..n {
            let mut s = a.west[c] + a.back[c] + a.south[c];
            if i_of(c) + 1 < nx {
                s += a.west[c + 1];
            }
            if j_of(c) + 1 < ny {
                s += a.back[c + nx];
            }
            if c + plane < n {
                s += a.south[c + plane];
            } else {
                s += 2.0 * rng.random_range(0.1..10.0); // Dirichlet on top
            }
            a.diag[c] = s;
        }
        a
    }

    /// Five-point (ny = 1) and seven-point systems against nalgebra's
    /// dense Cholesky.
    #[test]
    fn iccg_matches_a_dense_cholesky_solve() {
        for (nx, ny, nz) in [(7, 1, 11), (5, 4, 6)] {
            let a = random_system(nx, ny, nz, 3);
            let n = nx * ny * nz;
            let mut dense = nalgebra::DMatrix::<f64>::zeros(n, n);
            for c in 0..n {
                let mut e = vec![0.0; n];
                e[c] = 1.0;
                let mut col = vec![0.0; n];
                a.apply(&e, &mut col);
                for r in 0..n {
                    dense[(r, c)] = col[r];
                }
            }
            assert!((&dense - dense.transpose()).amax() == 0.0, "A is symmetric");
            let b: Vec<f64> = (0..n).map(|c| (c as f64 * 0.37).sin()).collect();
            let exact = dense
                .clone()
                .cholesky()
                .expect("SPD")
                .solve(&nalgebra::DVector::from_vec(b.clone()));
            let mut x = vec![0.0; n];
            let its = a.solve(&b, &mut x, 1e-12, 0.0, 500).unwrap();
            assert!(its < n, "{its}");
            for c in 0..n {
                assert!(
                    (x[c] - exact[c]).abs() < 1e-9 * exact.amax(),
                    "{nx}×{ny}×{nz}: cell {c}"
                );
            }
        }
    }

    #[test]
    fn a_singular_system_is_reported_with_its_worst_cell() {
        let mut a = random_system(4, 1, 4, 1);
        a.diag[5] = f64::NAN;
        let b = vec![1.0; 16];
        let mut x = vec![0.0; 16];
        let e = a.solve(&b, &mut x, 1e-10, 0.0, 50).unwrap_err();
        assert!(!e.relative_residual.is_finite() || e.relative_residual > 1e-10);
        assert_eq!(e.worst_cell, 5, "the cell of the broken row");
    }
}
