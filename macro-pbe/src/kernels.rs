//! Collision frequency kernels K(x, y) = c · shape(x, y) [docs/model.md §1],
//! x, y particle volumes in m³, c the kernel's coefficient (β0, β1, β2,
//! 2kT/3μ, η, ...) so that K is in m³/s.
//!
//! The aggregation kernel is K(t, x, y) = K0(t) · K(x, y) [T2.7]; the solver
//! works with particle numbers in the bed, so its rate constant is
//! β_ij(t) = K0(t) · K(x_i, x_j) / V_bed, in 1/s [docs/model.md §1].

use serde::Deserialize;

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields, tag = "kind")]
pub enum Shape {
    /// 1 (coefficient β0).
    Constant,
    /// x + y (β1).
    Sum,
    /// x y (β2).
    Product,
    /// (x^⅓ + y^⅓)(x^-⅓ + y^-⅓) [T2.9] (coefficient 2kT/3μ).
    Brownian,
    /// (x^⅓ + y^⅓)³ [T2.11, T4.4] (coefficient η).
    Shear,
    /// (x^⅓ + y^⅓)² sqrt(1/x² + 1/y²), the equipartition of kinetic energy
    /// kernel as the study gives it [T2.12]. (Hounslow's kinetic-theory form has
    /// sqrt(1/x + 1/y), from the reduced mass; this follows the spec.)
    Eke,
    /// (x^⅔ + y^⅔)(1/x + 1/y) [T2.18].
    Sastry,
    /// (x + y)^a / (x y)^b [T2.14], Peglow's a = 0.7105, b = 0.062 by default.
    Kapur {
        #[serde(default = "kapur_a")]
        a: f64,
        #[serde(default = "kapur_b")]
        b: f64,
    },
}

fn kapur_a() -> f64 {
    0.7105
}
fn kapur_b() -> f64 {
    0.062
}

impl Shape {
    pub fn eval(&self, x: f64, y: f64) -> f64 {
        match *self {
            Shape::Constant => 1.0,
            Shape::Sum => x + y,
            Shape::Product => x * y,
            Shape::Brownian => (x.cbrt() + y.cbrt()) * (1.0 / x.cbrt() + 1.0 / y.cbrt()),
            Shape::Shear => {
                let s = x.cbrt() + y.cbrt();
                s * s * s
            }
            Shape::Eke => {
                let s = x.cbrt() + y.cbrt();
                s * s * (1.0 / (x * x) + 1.0 / (y * y)).sqrt()
            }
            Shape::Sastry => (x.powf(2.0 / 3.0) + y.powf(2.0 / 3.0)) * (1.0 / x + 1.0 / y),
            Shape::Kapur { a, b } => (x + y).powf(a) / (x * y).powf(b),
        }
    }

    /// The kernel as a finite sum of products, shape(x, y) = Σ c x^a y^b
    /// (terms `(c, a, b)`), where it is one: what the fast birth terms
    /// ([`crate::fast_birth`], [`crate::geometric_birth`]) need.
    pub fn separable_terms(&self) -> Option<Vec<(f64, f64, f64)>> {
        const THIRD: f64 = 1.0 / 3.0;
        const TWO_THIRDS: f64 = 2.0 / 3.0;
        Some(match *self {
            Shape::Constant => vec![(1.0, 0.0, 0.0)],
            Shape::Sum => vec![(1.0, 1.0, 0.0), (1.0, 0.0, 1.0)],
            Shape::Product => vec![(1.0, 1.0, 1.0)],
            // (x^⅓ + y^⅓)(x^-⅓ + y^-⅓) = 2 + x^⅓ y^-⅓ + x^-⅓ y^⅓
            Shape::Brownian => vec![(2.0, 0.0, 0.0), (1.0, THIRD, -THIRD), (1.0, -THIRD, THIRD)],
            // (x^⅓ + y^⅓)³ = x + y + 3 x^⅔ y^⅓ + 3 x^⅓ y^⅔
            Shape::Shear => vec![
                (1.0, 1.0, 0.0),
                (1.0, 0.0, 1.0),
                (3.0, TWO_THIRDS, THIRD),
                (3.0, THIRD, TWO_THIRDS),
            ],
            // (x^⅔ + y^⅔)(1/x + 1/y) = x^-⅓ + y^-⅓ + x^⅔/y + y^⅔/x
            Shape::Sastry => vec![
                (1.0, -THIRD, 0.0),
                (1.0, 0.0, -THIRD),
                (1.0, TWO_THIRDS, -1.0),
                (1.0, -1.0, TWO_THIRDS),
            ],
            Shape::Eke | Shape::Kapur { .. } => return None,
        })
    }

    pub fn name(&self) -> &'static str {
        match self {
            Shape::Constant => "constant",
            Shape::Sum => "sum",
            Shape::Product => "product",
            Shape::Brownian => "brownian",
            Shape::Shear => "shear",
            Shape::Eke => "eke",
            Shape::Sastry => "sastry",
            Shape::Kapur { .. } => "kapur",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernels_are_symmetric_and_shear_is_rank_four() {
        let all = [
            Shape::Constant,
            Shape::Sum,
            Shape::Product,
            Shape::Brownian,
            Shape::Shear,
            Shape::Eke,
            Shape::Sastry,
            Shape::Kapur {
                a: 0.7105,
                b: 0.062,
            },
        ];
        for s in all {
            let (x, y) = (2.0e-9, 7.5e-9);
            assert!(
                (s.eval(x, y) - s.eval(y, x)).abs() <= 1e-15 * s.eval(x, y).abs(),
                "{s:?}"
            );
            assert!(s.eval(x, y) > 0.0);
        }
        // every separable form equals the kernel, both ways round
        for s in all {
            let Some(terms) = s.separable_terms() else {
                assert!(matches!(s, Shape::Eke | Shape::Kapur { .. }), "{s:?}");
                continue;
            };
            for (x, y) in [(1.0e-9, 1.0e-9), (2.0e-9, 7.5e-9), (3.0e-12, 5.0e-8)] {
                let sum = |x: f64, y: f64| -> f64 {
                    terms
                        .iter()
                        .map(|&(c, a, b)| c * x.powf(a) * y.powf(b))
                        .sum()
                };
                let k = s.eval(x, y);
                assert!((sum(x, y) - k).abs() <= 1e-13 * k, "{s:?} at ({x}, {y})");
                assert!((sum(y, x) - k).abs() <= 1e-13 * k, "{s:?} at ({y}, {x})");
            }
        }
        // (x^⅓ + y^⅓)³ = x + y + 3 x^⅔ y^⅓ + 3 x^⅓ y^⅔
        let (x, y): (f64, f64) = (3.0, 11.0);
        let r4 = x + y + 3.0 * x.powf(2.0 / 3.0) * y.cbrt() + 3.0 * x.cbrt() * y.powf(2.0 / 3.0);
        assert!((Shape::Shear.eval(x, y) - r4).abs() < 1e-12 * r4);
    }
}
