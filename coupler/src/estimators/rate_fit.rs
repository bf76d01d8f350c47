//! The study's fits of the aggregation rate over time [T6.2, docs/model.md §2.5]:
//! successful aggregations per rate window (1 s) fitted by least squares with
//! a straight line c0 + c1 t, a quadratic c0 + c1 t + c2 t², and an
//! exponential c0 e^(c1 t), each with its relative error ‖y − f‖₂ / ‖y‖₂.
//!
//! Choosing the form: the study takes the smallest relative error. A
//! quadratic contains the line, so that rule can never choose the line (a
//! test shows it); [`choose`] offers it as [`Choice::SmallestError`] and, as
//! the default, [`Choice::Aicc`]: the corrected Akaike criterion
//! n ln(RSS/n) + 2k + 2k(k+1)/(n−k−1), which charges the extra coefficient.

use schemas::messages::{K0Kind, K0Model};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateFit {
    pub model: K0Model,
    pub rel_err: f64,
    pub rss: f64,
    pub parameters: usize,
}

#[derive(serde::Serialize, serde::Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Choice {
    /// The study's rule [T6.2].
    SmallestError,
    /// Corrected Akaike information criterion.
    Aicc,
}

fn finish(kind: K0Kind, c: [f64; 3], t: &[f64], y: &[f64], parameters: usize) -> RateFit {
    let model = K0Model {
        kind,
        coefficients: c,
    };
    let rss: f64 = t
        .iter()
        .zip(y)
        .map(|(&t, &y)| (y - model.at(t)).powi(2))
        .sum();
    let norm: f64 = y.iter().map(|y| y * y).sum::<f64>();
    RateFit {
        model,
        rel_err: if norm > 0.0 { (rss / norm).sqrt() } else { 0.0 },
        rss,
        parameters,
    }
}

/// Least squares polynomial of degree 1 or 2 (normal equations, centred t).
pub fn polynomial(t: &[f64], y: &[f64], degree: usize) -> Option<RateFit> {
    let k = degree + 1;
    if t.len() < k {
        return None;
    }
    let tm = t.iter().sum::<f64>() / t.len() as f64;
    let mut a = [[0.0f64; 4]; 3];
    for (&ti, &yi) in t.iter().zip(y) {
        let s = ti - tm;
        let basis = [1.0, s, s * s];
        for r in 0..k {
            for c in 0..k {
                a[r][c] += basis[r] * basis[c];
            }
            a[r][3] += basis[r] * yi;
        }
    }
    let b = solve(a, k)?;
    // back from centred s = t − tm to t
    let c = match degree {
        1 => [b[0] - b[1] * tm, b[1], 0.0],
        _ => [
            b[0] - b[1] * tm + b[2] * tm * tm,
            b[1] - 2.0 * b[2] * tm,
            b[2],
        ],
    };
    let kind = if degree == 1 {
        K0Kind::Linear
    } else {
        K0Kind::Quadratic
    };
    Some(finish(kind, c, t, y, k))
}

/// Gauss–Jordan elimination with partial pivoting on the leading k×k block
/// of `a`, right-hand side in column 3.
fn solve(mut a: [[f64; 4]; 3], k: usize) -> Option<[f64; 3]> {
    for col in 0..k {
        let p = (col..k).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[p][col].abs() < 1e-300 {
            return None;
        }
        a.swap(col, p);
        for r in 0..k {
            if r != col {
                let f = a[r][col] / a[col][col];
                for c in (col..k).chain([3]) {
                    a[r][c] -= f * a[col][c];
                }
            }
        }
    }
    let mut x = [0.0; 3];
    for i in 0..k {
        x[i] = a[i][3] / a[i][i];
    }
    Some(x)
}

/// Least squares c0 e^(c1 t) by Gauss–Newton from the log-linear fit of the
/// positive points (the study's nonlinear least squares, not a fit of ln y).
pub fn exponential(t: &[f64], y: &[f64]) -> Option<RateFit> {
    let pos: Vec<(f64, f64)> = t
        .iter()
        .zip(y)
        .filter(|(_, y)| **y > 0.0)
        .map(|(&t, &y)| (t, y.ln()))
        .collect();
    if pos.len() < 2 || t.len() < 3 {
        return None;
    }
    let (pt, py): (Vec<f64>, Vec<f64>) = pos.into_iter().unzip();
    let start = polynomial(&pt, &py, 1)?.model.coefficients;
    let (mut c0, mut c1) = (start[0].exp(), start[1]);
    let tm = t.iter().sum::<f64>() / t.len() as f64;
    // parametrise as a e^(c1 (t − tm)) for conditioning
    let mut a = c0 * (c1 * tm).exp();
    let rss = |a: f64, c1: f64| {
        t.iter()
            .zip(y)
            .map(|(&t, &y)| (y - a * (c1 * (t - tm)).exp()).powi(2))
            .sum::<f64>()
    };
    let mut best = rss(a, c1);
    let mut lambda = 1e-3;
    for _ in 0..200 {
        let (mut jtj, mut jtr) = ([[0.0f64; 2]; 2], [0.0f64; 2]);
        for (&ti, &yi) in t.iter().zip(y) {
            let e = (c1 * (ti - tm)).exp();
            let r = yi - a * e;
            let j = [e, a * (ti - tm) * e];
            for p in 0..2 {
                for q in 0..2 {
                    jtj[p][q] += j[p] * j[q];
                }
                jtr[p] += j[p] * r;
            }
        }
        // Levenberg–Marquardt step
        let (m00, m11) = (jtj[0][0] * (1.0 + lambda), jtj[1][1] * (1.0 + lambda));
        let det = m00 * m11 - jtj[0][1] * jtj[1][0];
        if det.abs() < 1e-300 {
            break;
        }
        let da = (m11 * jtr[0] - jtj[0][1] * jtr[1]) / det;
        let dc = (m00 * jtr[1] - jtj[1][0] * jtr[0]) / det;
        let trial = rss(a + da, c1 + dc);
        if trial < best {
            let improvement = best - trial;
            a += da;
            c1 += dc;
            best = trial;
            lambda = (lambda / 3.0).max(1e-12);
            if improvement <= 1e-15 * best.max(1e-300) {
                break;
            }
        } else {
            lambda *= 4.0;
            if lambda > 1e12 {
                break;
            }
        }
    }
    c0 = a * (-c1 * tm).exp();
    Some(finish(K0Kind::Exponential, [c0, c1, 0.0], t, y, 2))
}

/// All three fits that could be made, line, quadratic, exponential.
pub fn fit_all(t: &[f64], y: &[f64]) -> Vec<RateFit> {
    [polynomial(t, y, 1), polynomial(t, y, 2), exponential(t, y)]
        .into_iter()
        .flatten()
        .filter(RateFit::is_finite)
        .collect()
}

impl RateFit {
    /// A fit whose coefficients, residual and relative error are all
    /// finite numbers. One that is not (a singular system on windows too
    /// short for the form) is no fit: it is left out, so that no
    /// non-finite number is published (JSON has none: it would be
    /// written as null, which no reader takes for a number).
    pub fn is_finite(&self) -> bool {
        self.model.coefficients.iter().all(|c| c.is_finite())
            && self.rss.is_finite()
            && self.rel_err.is_finite()
    }
}

/// The chosen fit among `fits` (of the same data, n points).
pub fn choose(fits: &[RateFit], n: usize, rule: Choice) -> Option<RateFit> {
    let score = |f: &RateFit| match rule {
        Choice::SmallestError => f.rel_err,
        // least squares: −2ℓ = n ln(RSS/n) up to a constant
        Choice::Aicc => crate::stats::likelihood::aicc(
            n as f64 * (f.rss.max(1e-300) / n as f64).ln(),
            f.parameters,
            n,
        ),
    };
    fits.iter()
        .copied()
        .min_by(|a, b| score(a).total_cmp(&score(b)))
}

#[cfg(test)]
mod tests {
    /// Degenerate windows (all at one time, at times 1e-3 s apart around
    /// a large t, a rate of zero or of one huge value) give only finite
    /// fits, or none.
    #[test]
    fn every_fit_published_is_finite() {
        let cases: [(Vec<f64>, Vec<f64>); 5] = [
            (vec![3.0; 6], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
            (
                (0..6000).map(|k| 3.0 + 1e-3 * k as f64).collect(),
                (0..6000)
                    .map(|k| if k % 997 == 0 { 1e3 } else { 0.0 })
                    .collect(),
            ),
            (vec![1.0, 2.0, 3.0], vec![0.0; 3]),
            (vec![1.0, 2.0, 3.0, 4.0], vec![1e300, 0.0, 1e300, 0.0]),
            (
                vec![1e-300, 2e-300, 3e-300, 4e-300],
                vec![1.0, 0.0, 1.0, 0.0],
            ),
        ];
        for (t, y) in &cases {
            for f in fit_all(t, y) {
                assert!(f.is_finite(), "{f:?} of {} points", t.len());
            }
        }
    }

    use super::*;

    fn times() -> Vec<f64> {
        (0..27).map(|k| 3.5 + k as f64).collect()
    }

    #[test]
    fn noiseless_curves_are_recovered_exactly() {
        let t = times();
        let cases = [
            (K0Kind::Linear, [40.0, -0.8, 0.0]),
            (K0Kind::Quadratic, [40.0, -1.5, 0.02]),
            (K0Kind::Exponential, [45.0, -0.04, 0.0]),
        ];
        for (kind, c) in cases {
            let m = K0Model {
                kind,
                coefficients: c,
            };
            let y: Vec<f64> = t.iter().map(|&t| m.at(t)).collect();
            let fit = match kind {
                K0Kind::Linear => polynomial(&t, &y, 1),
                K0Kind::Quadratic => polynomial(&t, &y, 2),
                _ => exponential(&t, &y),
            }
            .unwrap();
            for (a, b) in fit.model.coefficients.iter().zip(c) {
                assert!(
                    (a - b).abs() < 1e-8 * b.abs().max(1.0),
                    "{kind:?}: {:?} vs {c:?}",
                    fit.model.coefficients
                );
            }
            assert!(fit.rel_err < 1e-10, "{kind:?}: {}", fit.rel_err);
        }
    }
}
