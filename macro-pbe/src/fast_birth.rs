//! The exact discrete right-hand side by FFT, for separable kernels on a
//! uniform grid [docs/model.md §1.1].
//!
//! On pivots k·V0 the birth term is a convolution: newborns of classes i
//! and j land on class i + j. A kernel that is a sum of products,
//! β(x, y) = Σ_m c_m x^(a_m) y^(b_m), makes it a sum of convolutions of
//! the sequences x^a N and x^b N, each an FFT away:
//!
//! * constant: 1;
//! * sum: x + y (one convolution, twice: conv(xN, N) = conv(N, yN));
//! * product: x y;
//! * shear: (x^⅓ + y^⅓)³ = x + y + 3 x^⅔ y^⅓ + 3 x^⅓ y^⅔ (two convolutions).
//!
//! The death term N_k Σ_j β(x_k, x_j) N_j is N_k Σ_m c_m x_k^(a_m) M_(b_m),
//! with the moments M_b = Σ_j x_j^b N_j: O(I). A right-hand side is then
//! O(I log I) in place of the pair table's O(I²), and needs no table (a
//! 4096-cell table is 8.4 million pairs, ~300 MB). The FFT's round-off is
//! relative to the largest convolution entry, not to each entry: births
//! past the state's support (where the direct sum is exactly zero) are
//! set to zero, and inside it the two agree to ~1e-13 of the gross flux.

use std::sync::{Arc, Mutex};

use realfft::num_complex::Complex;
use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};

use crate::kernels::Shape;

/// A term c · x^a · y^b, exponents as indices into [`FastBirth::powers`].
type Term = (f64, usize, usize);

pub(crate) struct FastBirth {
    cells: usize,
    v0_m3: f64,
    /// x_i^p for each exponent used, p in `EXPONENTS` order.
    powers: Vec<Vec<f64>>,
    /// B_c = ½ Σ c conv(x^a N, x^b N)[c] (c = i + j, 0-based classes).
    birth: Vec<Term>,
    /// D_k = N_k Σ c x_k^a M_b.
    death: Vec<Term>,
    forward: Arc<dyn RealToComplex<f64>>,
    inverse: Arc<dyn ComplexToReal<f64>>,
    buffers: Mutex<Buffers>,
}

struct Buffers {
    real: Vec<f64>,
    /// One spectrum per exponent, of the state and of the direction.
    spectra: Vec<Vec<Complex<f64>>>,
    sum: Vec<Complex<f64>>,
    scratch: Vec<Complex<f64>>,
}

/// The exponents the kernels use: 0, 1, ⅓, ⅔.
const EXPONENTS: [f64; 4] = [0.0, 1.0, 1.0 / 3.0, 2.0 / 3.0];

/// The birth and death terms of `shape` from its separable form
/// ([`Shape::separable_terms`]), if every exponent is one of [`EXPONENTS`]
/// (constant, sum, product, shear; Brownian's and Sastry's negative powers
/// are not). The deaths take the terms as they are; the births merge each
/// term with its mirror, c x^a y^b + c' x^b y^a → (c + c') x^a y^b, as the
/// convolution of x^a N with x^b N is that of x^b N with x^a N.
fn terms_of(shape: Shape) -> Option<(Vec<Term>, Vec<Term>)> {
    let index = |p: f64| EXPONENTS.iter().position(|&e| (e - p).abs() < 1e-12);
    let death: Vec<Term> = shape
        .separable_terms()?
        .into_iter()
        .map(|(c, a, b)| Some((c, index(a)?, index(b)?)))
        .collect::<Option<_>>()?;
    let mut birth: Vec<Term> = Vec::new();
    for &(c, a, b) in &death {
        match birth.iter_mut().find(|t| (t.1, t.2) == (b, a)) {
            Some(mirror) => mirror.0 += c,
            None => birth.push((c, a, b)),
        }
    }
    Some((birth, death))
}

impl FastBirth {
    /// The FFT right-hand side for `shape` on the uniform grid of `cells`
    /// pivots k·V0, if the kernel is separable.
    pub(crate) fn new(shape: Shape, cells: usize, v0_m3: f64) -> Option<Self> {
        let (birth, death) = terms_of(shape)?;
        let len = (2 * cells).next_power_of_two();
        let mut planner = RealFftPlanner::<f64>::new();
        let forward = planner.plan_fft_forward(len);
        let inverse = planner.plan_fft_inverse(len);
        let powers = EXPONENTS
            .iter()
            .map(|&p| (1..=cells).map(|k| (k as f64 * v0_m3).powf(p)).collect())
            .collect();
        let spectrum = forward.make_output_vec();
        let scratch = forward
            .make_scratch_vec()
            .into_iter()
            .chain(inverse.make_scratch_vec())
            .collect();
        let buffers = Mutex::new(Buffers {
            real: forward.make_input_vec(),
            spectra: vec![spectrum.clone(); 2 * EXPONENTS.len()],
            sum: spectrum,
            scratch,
        });
        Some(FastBirth {
            cells,
            v0_m3,
            powers,
            birth,
            death,
            forward,
            inverse,
            buffers,
        })
    }

    /// M_p = Σ_j x_j^p y_j for each exponent.
    fn moments(&self, y: &[f64]) -> Vec<f64> {
        self.powers
            .iter()
            .map(|x| x.iter().zip(y).map(|(a, b)| a * b).sum())
            .collect()
    }

    /// ¼ Σ c [conv(x^a y, x^b z) + conv(x^a z, x^b y)], the births' form
    /// symmetric in (y, z): with (N, N) the births, with (N, v) half their
    /// derivative along v. Added into `dy` at the newborns' classes;
    /// returns the volume rate of the births past the grid (in V0 · rate).
    fn births(&self, scale: f64, y: &[f64], z: &[f64], dy: &mut [f64]) -> f64 {
        let n = self.cells;
        let last = |s: &[f64]| s.iter().rposition(|&a| a != 0.0);
        let (Some(ly), Some(lz)) = (last(y), last(z)) else {
            return 0.0;
        };
        let support = ly + lz; // the largest i + j with N_i, z_j ≠ 0
        let mut b = self
            .buffers
            .lock()
            .expect("the FFT buffers are not shared across a panic");
        let Buffers {
            real,
            spectra,
            sum,
            scratch,
        } = &mut *b;
        let (ny, nz) = spectra.split_at_mut(EXPONENTS.len());
        let used = |p: usize| self.birth.iter().any(|&(_, a, b)| a == p || b == p);
        for p in 0..EXPONENTS.len() {
            if !used(p) {
                continue;
            }
            for (which, out) in [(y, &mut ny[p]), (z, &mut nz[p])] {
                real.fill(0.0);
                for (r, (x, s)) in real.iter_mut().zip(self.powers[p].iter().zip(which)) {
                    *r = x * s;
                }
                let (fwd_scratch, _) = scratch.split_at_mut(self.forward.get_scratch_len());
                self.forward
                    .process_with_scratch(real, out, fwd_scratch)
                    .expect("buffer lengths are the plan's");
            }
        }
        sum.fill(Complex::new(0.0, 0.0));
        for &(c, a, bb) in &self.birth {
            // ½ c [conv(x^a y, x^b z) + conv(x^a z, x^b y)] / 2: the mean of
            // the two orders keeps the form symmetric in (y, z)
            let w = 0.25 * c;
            for f in 0..sum.len() {
                sum[f] += (ny[a][f] * nz[bb][f] + nz[a][f] * ny[bb][f]) * w;
            }
        }
        let (_, inv_scratch) = scratch.split_at_mut(self.forward.get_scratch_len());
        // a real signal's spectrum: the zero and Nyquist bins are real
        sum[0].im = 0.0;
        let end = sum.len() - 1;
        sum[end].im = 0.0;
        self.inverse
            .process_with_scratch(
                sum,
                real,
                &mut inv_scratch[..self.inverse.get_scratch_len()],
            )
            .expect("buffer lengths are the plan's");
        let norm = scale / real.len() as f64;
        let mut lost = 0.0;
        for (c, &value) in real.iter().enumerate().take(support + 1) {
            let rate = value * norm;
            // classes i + j (0-based c) are born at class c + 1
            if c + 1 < n {
                dy[c + 1] += rate;
            } else {
                lost += rate * (c + 2) as f64;
            }
        }
        lost
    }

    /// dy/dt at `y` (state length cells + 1, the last the lost volume / V0).
    pub(crate) fn eval(&self, scale: f64, y: &[f64], dy: &mut [f64]) {
        let n = self.cells;
        dy.fill(0.0);
        let lost = self.births(scale, &y[..n], &y[..n], dy);
        let m = self.moments(&y[..n]);
        for k in 0..n {
            let rate: f64 = self
                .death
                .iter()
                .map(|&(c, a, b)| c * self.powers[a][k] * m[b])
                .sum();
            dy[k] -= scale * y[k] * rate;
        }
        dy[n] = lost;
    }

    /// J(y)·v.
    pub(crate) fn jvp(&self, scale: f64, y: &[f64], v: &[f64], out: &mut [f64]) {
        let n = self.cells;
        out.fill(0.0);
        let lost = 2.0 * self.births(scale, &y[..n], &v[..n], out);
        // the births' derivative is twice the symmetric form in (N, v)
        for o in out[..n].iter_mut() {
            *o *= 2.0;
        }
        let (my, mv) = (self.moments(&y[..n]), self.moments(&v[..n]));
        for k in 0..n {
            let (mut with_y, mut with_v) = (0.0, 0.0);
            for &(c, a, b) in &self.death {
                with_y += c * self.powers[a][k] * my[b];
                with_v += c * self.powers[a][k] * mv[b];
            }
            out[k] -= scale * (v[k] * with_y + y[k] * with_v);
        }
        out[n] = lost;
    }

    /// Σ_k β(x_i, x_k) |y_k| per class i (the loss-rate coefficients).
    pub(crate) fn loss_rates(&self, scale: f64, y: &[f64]) -> Vec<f64> {
        let n = self.cells;
        let abs: Vec<f64> = y[..n].iter().map(|a| a.abs()).collect();
        let m = self.moments(&abs);
        (0..n)
            .map(|k| {
                scale
                    * self
                        .death
                        .iter()
                        .map(|&(c, a, b)| c * self.powers[a][k] * m[b])
                        .sum::<f64>()
            })
            .collect()
    }
}

impl std::fmt::Debug for FastBirth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FastBirth")
            .field("cells", &self.cells)
            .field("v0_m3", &self.v0_m3)
            .field("fft_len", &self.forward.len())
            .finish()
    }
}

#[cfg(test)]
mod tests {
    /// The terms from the separable forms are the hand-written ones the
    /// FFT right-hand side began with (births merged with their mirrors).
    #[test]
    fn the_terms_come_from_the_separable_forms() {
        use super::terms_of;
        let sorted = |mut v: Vec<(f64, usize, usize)>| {
            v.sort_by_key(|t| (t.1, t.2));
            v
        };
        for (shape, birth, death) in [
            (Shape::Constant, vec![(1.0, 0, 0)], vec![(1.0, 0, 0)]),
            (
                Shape::Sum,
                vec![(2.0, 1, 0)],
                vec![(1.0, 1, 0), (1.0, 0, 1)],
            ),
            (Shape::Product, vec![(1.0, 1, 1)], vec![(1.0, 1, 1)]),
            (
                Shape::Shear,
                vec![(2.0, 1, 0), (6.0, 3, 2)],
                vec![(1.0, 1, 0), (3.0, 3, 2), (3.0, 2, 3), (1.0, 0, 1)],
            ),
        ] {
            let (b, d) = terms_of(shape).unwrap();
            assert_eq!(b, birth, "{shape:?}");
            assert_eq!(sorted(d), sorted(death), "{shape:?}");
        }
        assert!(terms_of(Shape::Brownian).is_none() && terms_of(Shape::Sastry).is_none());
        assert!(terms_of(Shape::Eke).is_none());
    }

    use crate::grid::Grid;
    use crate::kernels::Shape;
    use crate::scheme::{Method, Scheme};

    /// The FFT right-hand side and its Jacobian-vector product against the
    /// pair table's, for every separable kernel, on a 300-cell grid with
    /// the last third empty: equal to 1e-12 of the gross flux (the largest
    /// death rate), exactly zero past the state's support, and the volume
    /// balance (on the grid plus off it) to round-off.
    #[test]
    fn the_fft_right_hand_side_equals_the_direct_sum() {
        let n = 300;
        let grid = Grid::uniform(n, 1e-9).unwrap();
        let y: Vec<f64> = (0..=n)
            .map(|k| {
                if k < 200 {
                    1e3 * (-(k as f64) / 30.0).exp() * (1.0 + 0.3 * (k as f64).sin())
                } else {
                    0.0
                }
            })
            .collect();
        let v: Vec<f64> = (0..=n)
            .map(|k| if k < 150 { (k as f64 * 0.7).cos() } else { 0.0 })
            .collect();
        for shape in [Shape::Constant, Shape::Sum, Shape::Product, Shape::Shear] {
            let direct =
                Scheme::with_fast_birth(Method::ExactDiscrete, grid.clone(), shape, false).unwrap();
            let fft =
                Scheme::with_fast_birth(Method::ExactDiscrete, grid.clone(), shape, true).unwrap();
            assert!(fft.is_fft() && !direct.is_fft());
            let scale = 1e-3 / shape.eval(1e-9, 1e-9);
            let mut work = vec![0.0; direct.jvp_work_len()];
            let (mut a, mut b) = (vec![0.0; n + 1], vec![0.0; n + 1]);
            direct.eval(scale, &y, &mut a, &mut work);
            fft.eval(scale, &y, &mut b, &mut work);
            let gross = direct
                .loss_rates(scale, &y)
                .iter()
                .zip(&y)
                .map(|(d, n)| d * n)
                .fold(0.0, f64::max);
            for k in 0..n {
                assert!(
                    (a[k] - b[k]).abs() <= 1e-12 * gross,
                    "{shape:?} class {}: {} against {}",
                    k + 1,
                    b[k],
                    a[k]
                );
            }
            assert!(
                (a[n] - b[n]).abs() <= 1e-12 * gross * n as f64,
                "{shape:?} lost: {} against {}",
                b[n],
                a[n]
            );
            // past the support (classes 200 + 200 = 400 > n: every class is
            // reachable here, so test with a state of support 100)
            let short: Vec<f64> = y
                .iter()
                .enumerate()
                .map(|(k, &a)| if k < 100 { a } else { 0.0 })
                .collect();
            fft.eval(scale, &short, &mut b, &mut work);
            assert!(
                b[200..n].iter().all(|&r| r == 0.0),
                "{shape:?}: births past the support"
            );
            let volume: f64 = (0..n).map(|k| b[k] * (k + 1) as f64).sum::<f64>() + b[n];
            let flux: f64 = (0..n).map(|k| (b[k] * (k + 1) as f64).abs()).sum();
            assert!(
                volume.abs() < 1e-12 * flux,
                "{shape:?}: volume rate {volume} of {flux}"
            );
            direct.jvp(scale, &y, &v, &mut a, &mut work);
            fft.jvp(scale, &y, &v, &mut b, &mut work);
            let size = a.iter().map(|x| x.abs()).fold(0.0, f64::max);
            for k in 0..=n {
                assert!(
                    (a[k] - b[k]).abs() <= 1e-11 * size,
                    "{shape:?} J·v {k}: {} against {}",
                    b[k],
                    a[k]
                );
            }
        }
    }
}
