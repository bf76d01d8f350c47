//! The regularised incomplete gamma and beta functions and their inverses,
//! accurate in both tails and in bounded time at any argument size.
//!
//! Why not a general library: statrs 0.19's `inv_beta_reg` loops for
//! minutes (or returns wrong values) in the lower tail at large b, e.g.
//! `Beta(1, 2e7).inverse_cdf(0.025)`, which is K0's interval at the study's
//! counts (statrs issue #435). What is here:
//!
//! * every power prefactor x^a e^(−x)/Γ(a) and x^a (1−x)^b / B(a, b) in
//!   Loader's saddle-point form (Stirling remainders and `bd0`), so that
//!   nothing cancels at a = 10¹⁰;
//! * P(a, x), Q(a, x) by their series and continued fraction for a < 1000
//!   and by Temme's uniform expansion (two terms, DLMF 8.12) above, whose
//!   truncation moves a quantile by ~c₂/a² ≈ 4e-9 absolute at a = 1000;
//! * I_x(a, b) by the continued fraction on its converging side;
//! * quantiles by Newton's method on the logarithm of the tail that is
//!   small, in the logarithm of x or of 1 − x (whichever is small),
//!   safeguarded by a bracket: at most [`MAX_SOLVER_STEPS`] evaluations.

use statrs::function::erf::erfc;

const LN_SQRT_2PI: f64 = 0.918_938_533_204_672_7;
/// Above this a, P and Q come from Temme's uniform expansion.
const TEMME_FROM: f64 = 1000.0;
/// Evaluations of a tail in one quantile: bracket search plus Newton.
pub const MAX_SOLVER_STEPS: usize = 200;
/// Terms of a series or continued fraction before it is called converged
/// anyway (a bound on the time; the domain used here needs far fewer).
const MAX_TERMS: usize = 2_000_000;

/// δ(z) = lnΓ(z) − (z − ½) ln z + z − ½ ln 2π, Stirling's remainder, z > 0.
fn stirling_remainder(z: f64) -> f64 {
    if z >= 10.0 {
        let r = 1.0 / z;
        let r2 = r * r;
        r * (1.0 / 12.0
            - r2 * (1.0 / 360.0
                - r2 * (1.0 / 1260.0
                    - r2 * (1.0 / 1680.0 - r2 * (1.0 / 1188.0 - r2 * 691.0 / 360_360.0)))))
    } else {
        ln_gamma(z) - (z - 0.5) * z.ln() + z - LN_SQRT_2PI
    }
}

/// lnΓ(z) for z > 0: Stirling's series after shifting z above 10.
pub fn ln_gamma(z: f64) -> f64 {
    let mut shift = 0.0;
    let mut product = 1.0;
    let mut w = z;
    while w < 10.0 {
        product *= w;
        w += 1.0;
    }
    if product != 1.0 {
        shift = product.ln();
    }
    (w - 0.5) * w.ln() - w + LN_SQRT_2PI + stirling_remainder(w) - shift
}

/// Loader's deviance term x ln(x/m) + m − x, without cancellation.
fn bd0(x: f64, m: f64) -> f64 {
    if x == 0.0 {
        return m;
    }
    if (x - m).abs() < 0.1 * (x + m) {
        let mut v = (x - m) / (x + m);
        let mut s = (x - m) * v;
        let mut ej = 2.0 * x * v;
        v *= v;
        for j in 1..1000 {
            ej *= v;
            let s1 = s + ej / (2 * j + 1) as f64;
            if s1 == s {
                return s1;
            }
            s = s1;
        }
        return s;
    }
    x * (x / m).ln() + m - x
}

/// x^a e^(−x) / Γ(a + 1).
fn gamma_prefactor(a: f64, x: f64) -> f64 {
    if x == 0.0 {
        return 0.0;
    }
    (-bd0(a, x) - stirling_remainder(a)).exp() / (2.0 * std::f64::consts::PI * a).sqrt()
}

/// (P(a, x), Q(a, x)), the regularised lower and upper incomplete gamma
/// functions, each accurate to a few ulps of itself, a > 0, x ≥ 0.
pub fn gamma_tails(a: f64, x: f64) -> (f64, f64) {
    if x <= 0.0 {
        return (0.0, 1.0);
    }
    if a >= TEMME_FROM {
        return temme_tails(a, x);
    }
    let d = gamma_prefactor(a, x);
    if x < a + 1.0 {
        // P = x^a e^(−x)/Γ(a+1) Σ x^n / ((a+1)…(a+n))
        let (mut term, mut sum, mut ap) = (1.0, 1.0, a);
        for _ in 0..MAX_TERMS {
            ap += 1.0;
            term *= x / ap;
            sum += term;
            if term < sum * 1e-17 {
                break;
            }
        }
        let p = d * sum;
        (p, 1.0 - p)
    } else {
        // Q = x^a e^(−x)/Γ(a) / (x + 1 − a − 1(1 − a)/(x + 3 − a − …)), Lentz
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut dd = 1.0 / b;
        let mut h = dd;
        for i in 1..MAX_TERMS {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            dd = an * dd + b;
            if dd.abs() < tiny {
                dd = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            dd = 1.0 / dd;
            let del = dd * c;
            h *= del;
            if (del - 1.0).abs() < 1e-16 {
                break;
            }
        }
        let q = a * d * h;
        (1.0 - q, q)
    }
}

/// Temme's uniform expansion [DLMF 8.12.3, 8.12.8–9]:
/// Q = ½ erfc(η √(a/2)) + e^(−aη²/2)/√(2πa) (c₀(η) + c₁(η)/a), with
/// ½aη² = bd0(a, x) and sign η = sign(x − a).
fn temme_tails(a: f64, x: f64) -> (f64, f64) {
    let dev = bd0(a, x);
    let eta = (2.0 * dev / a).sqrt().copysign(x - a);
    let lm1 = (x - a) / a; // λ − 1
    let (c0, c1) = if eta.abs() < 1e-3 {
        (
            -1.0 / 3.0 + eta / 12.0 - 2.0 / 135.0 * eta * eta,
            -1.0 / 540.0 - eta / 288.0,
        )
    } else {
        (
            1.0 / lm1 - 1.0 / eta,
            1.0 / (eta * eta * eta)
                - 1.0 / (lm1 * lm1 * lm1)
                - 1.0 / (lm1 * lm1)
                - 1.0 / (12.0 * lm1),
        )
    };
    let r = (-dev).exp() / (2.0 * std::f64::consts::PI * a).sqrt() * (c0 + c1 / a);
    let u = eta * (0.5 * a).sqrt();
    (0.5 * erfc(-u) - r, 0.5 * erfc(u) + r)
}

/// x^a y^b / B(a, b) with y = 1 − x, in Loader's form.
fn beta_prefactor(a: f64, b: f64, x: f64, y: f64) -> f64 {
    if x <= 0.0 || y <= 0.0 {
        return 0.0;
    }
    let c = a + b;
    let log = stirling_remainder(c)
        - stirling_remainder(a)
        - stirling_remainder(b)
        - bd0(a, c * x)
        - bd0(b, c * y);
    (a * b / (2.0 * std::f64::consts::PI * c)).sqrt() * log.exp()
}

/// The continued fraction of I_x(a, b) without its prefactor (modified Lentz).
/// `y` = 1 − x keeps the first term's digits when x is near 1.
fn beta_fraction(a: f64, b: f64, x: f64, y: f64) -> f64 {
    let tiny = 1e-300;
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    // 1 − (a + b)x/(a + 1) = (1 − b + (a + b)y)/(a + 1)
    let mut d = if x < 0.5 {
        1.0 - qab * x / qap
    } else {
        (1.0 - b + qab * y) / qap
    };
    if d.abs() < tiny {
        d = tiny;
    }
    d = 1.0 / d;
    let mut h = d;
    // one step of the modified Lentz algorithm for the partial numerator
    // aa: (c, d) ← (1 + aa/c, 1/(1 + aa d)), the convergent times c·d
    let step = |aa: f64, c: &mut f64, d: &mut f64| {
        *d = 1.0 + aa * *d;
        if d.abs() < tiny {
            *d = tiny;
        }
        *c = 1.0 + aa / *c;
        if c.abs() < tiny {
            *c = tiny;
        }
        *d = 1.0 / *d;
        *c * *d
    };
    for m in 1..MAX_TERMS {
        let m = m as f64;
        let m2 = 2.0 * m;
        h *= step(m * (b - m) * x / ((qam + m2) * (a + m2)), &mut c, &mut d);
        let del = step(
            -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2)),
            &mut c,
            &mut d,
        );
        h *= del;
        if (del - 1.0).abs() < 1e-16 {
            break;
        }
    }
    h
}

/// (I_x(a, b), 1 − I_x(a, b)) with y = 1 − x given separately (so that a
/// tiny 1 − x keeps its digits), a, b > 0.
pub fn beta_tails(a: f64, b: f64, x: f64, y: f64) -> (f64, f64) {
    if x <= 0.0 {
        return (0.0, 1.0);
    }
    if y <= 0.0 {
        return (1.0, 0.0);
    }
    let pre = beta_prefactor(a, b, x, y);
    if x < (a + 1.0) / (a + b + 2.0) {
        let lower = pre * beta_fraction(a, b, x, y) / a;
        (lower, 1.0 - lower)
    } else {
        let upper = pre * beta_fraction(b, a, y, x) / b;
        (1.0 - upper, upper)
    }
}

/// Which tail a quantile is asked of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tail {
    /// P(X ≤ x) = target.
    Lower,
    /// P(X > x) = target.
    Upper,
}

/// Newton's method on g(u) = ln(tail(u)) − ln(target) from `u0`,
/// safeguarded: every evaluation narrows a bracket [lo, hi] of the root;
/// a Newton step that leaves the bracket is replaced by its midpoint, or,
/// while the bracket is open on one side, by a step of at most 2^j towards
/// the root. `eval(u)` returns (tail, d tail/du); the tail falls with u
/// when `falling`. At most [`MAX_SOLVER_STEPS`] evaluations.
fn solve_log(
    mut eval: impl FnMut(f64) -> (f64, f64),
    target: f64,
    falling: bool,
    u0: f64,
    u_range: (f64, f64),
) -> f64 {
    let ln_target = target.ln();
    // g rises with u
    let mut g = |u: f64| {
        let (f, df) = eval(u);
        let f = f.max(f64::MIN_POSITIVE);
        let (v, dv) = (f.ln() - ln_target, df / f);
        if falling { (-v, -dv) } else { (v, dv) }
    };
    let (mut lo, mut hi) = u_range;
    let (mut lo_known, mut hi_known) = (false, false);
    let mut u = u0.clamp(lo, hi);
    let mut reach = 1.0;
    for _ in 0..MAX_SOLVER_STEPS {
        let (gu, dg) = g(u);
        if gu == 0.0 {
            return u;
        }
        if gu < 0.0 {
            lo = u;
            lo_known = true;
        } else {
            hi = u;
            hi_known = true;
        }
        let newton = u - gu / dg;
        let tol = 4.0 * f64::EPSILON * u.abs().max(1.0);
        if (newton - u).abs() <= tol {
            return newton;
        }
        let next = if newton.is_finite() && newton > lo && newton < hi {
            // an open side: a Newton step may not run off further than 2^j
            if (!hi_known && newton > u + reach) || (!lo_known && newton < u - reach) {
                reach *= 2.0;
                u + reach.copysign(newton - u)
            } else {
                newton
            }
        } else if lo_known && hi_known {
            0.5 * (lo + hi)
        } else {
            reach *= 2.0;
            let step = u - reach.copysign(gu);
            // halfway to the end of the range rather than onto it
            if step > lo && step < hi {
                step
            } else if gu > 0.0 {
                0.5 * (u + lo)
            } else {
                0.5 * (u + hi)
            }
        };
        if (next - u).abs() <= tol || (lo_known && hi_known && hi - lo <= tol) {
            return next;
        }
        u = next;
    }
    u
}

/// x with P(a, x) = target (`Tail::Lower`) or Q(a, x) = target (`Upper`),
/// a > 0, 0 < target < 1.
pub fn gamma_quantile(a: f64, target: f64, tail: Tail) -> f64 {
    // Wilson–Hilferty start (χ² with 2a degrees of freedom, halved)
    let z = normal_quantile(match tail {
        Tail::Lower => target,
        Tail::Upper => 1.0 - target,
    });
    let base = 1.0 - 1.0 / (9.0 * a) + z / (3.0 * a.sqrt());
    let x0 = if base > 0.0 {
        a * base.powi(3)
    } else {
        // lower tail at small a: P ≈ x^a / Γ(a + 1)
        ((target.ln() + ln_gamma(a + 1.0)) / a).exp()
    };
    let u = solve_log(
        |u| {
            let x = u.exp();
            let (p, q) = gamma_tails(a, x);
            // dP/du = x · x^(a−1) e^(−x)/Γ(a) = a · x^a e^(−x)/Γ(a + 1)
            let dp = a * gamma_prefactor(a, x);
            match tail {
                Tail::Lower => (p, dp),
                Tail::Upper => (q, -dp),
            }
        },
        target,
        tail == Tail::Upper,
        x0.max(f64::MIN_POSITIVE).ln(),
        (-745.0, 709.0),
    );
    u.exp()
}

/// (x, 1 − x) where the tail of a distribution on (0, 1) takes `target`:
/// `tails(x, y)` gives (F(x), 1 − F(x)) with y = 1 − x, `density(x, y)`
/// F′(x), `mean` its mean. The solve runs in ln x, or in ln(1 − x) when
/// the mean is above ½, so that the small one of x and 1 − x keeps its
/// digits; both are returned.
fn unit_quantile(
    tails: impl Fn(f64, f64) -> (f64, f64),
    density: impl Fn(f64, f64) -> f64,
    mean: f64,
    target: f64,
    tail: Tail,
) -> (f64, f64) {
    let in_y = mean > 0.5;
    let at = |u: f64| {
        if in_y {
            (-u.exp_m1(), u.exp())
        } else {
            (u.exp(), -u.exp_m1())
        }
    };
    let u0 = if in_y { (1.0 - mean).ln() } else { mean.ln() };
    let u = solve_log(
        |u| {
            let (x, y) = at(u);
            let (lower, upper) = tails(x, y);
            // dF/du: x F′ for u = ln x, −y F′ for u = ln(1 − x)
            let d = if in_y {
                -y * density(x, y)
            } else {
                x * density(x, y)
            };
            match tail {
                Tail::Lower => (lower, d),
                Tail::Upper => (upper, -d),
            }
        },
        target,
        (tail == Tail::Upper) != in_y,
        u0,
        (-745.0, 0.0),
    );
    at(u)
}

/// (x, 1 − x) with I_x(a, b) = target (`Tail::Lower`) or 1 − I_x(a, b) =
/// target (`Upper`), a, b > 0, 0 < target < 1.
pub fn beta_quantile(a: f64, b: f64, target: f64, tail: Tail) -> (f64, f64) {
    unit_quantile(
        |x, y| beta_tails(a, b, x, y),
        |x, y| beta_prefactor(a, b, x, y) / (x * y),
        a / (a + b),
        target,
        tail,
    )
}

/// The binomial probability of j successes in n trials, Loader's form:
/// accurate to a few ulps at any n (R's `dbinom_raw`).
fn binomial_pmf(j: f64, n: f64, p: f64, q: f64) -> f64 {
    let ln_q = if p < 0.5 { (-p).ln_1p() } else { q.ln() };
    let ln_p = if q < 0.5 { (-q).ln_1p() } else { p.ln() };
    if j == 0.0 {
        return (n * ln_q).exp();
    }
    if j == n {
        return (n * ln_p).exp();
    }
    let lc = stirling_remainder(n)
        - stirling_remainder(j)
        - stirling_remainder(n - j)
        - bd0(j, n * p)
        - bd0(n - j, n * q);
    lc.exp() * (n / (2.0 * std::f64::consts::PI * j * (n - j))).sqrt()
}

/// (P(X ≥ k), P(X < k)) for X ~ Binomial(n, p), q = 1 − p given apart,
/// 1 ≤ k ≤ n: that is (I_p(k, n − k + 1), its complement). The tail on the
/// far side of the mean is summed term by term from k outwards, where the
/// terms fall (all positive, so a tail of 1e-300 keeps its digits); the
/// other is its complement. Cost O(√(npq)) terms at most.
pub fn binomial_tails(k: f64, n: f64, p: f64, q: f64) -> (f64, f64) {
    if p <= 0.0 {
        return (0.0, 1.0);
    }
    if q <= 0.0 {
        return (1.0, 0.0);
    }
    if n * p < k {
        // P(X ≥ k) = Σ_{j ≥ k}; pmf(j + 1) = pmf(j) (n − j) p / ((j + 1) q)
        let mut term = binomial_pmf(k, n, p, q);
        let mut sum = term;
        let mut j = k;
        for _ in 0..MAX_TERMS {
            if j >= n || term <= sum * 1e-17 {
                break;
            }
            term *= (n - j) * p / ((j + 1.0) * q);
            sum += term;
            j += 1.0;
        }
        (sum, 1.0 - sum)
    } else {
        // P(X ≤ k − 1) = Σ_{j ≤ k − 1}; pmf(j − 1) = pmf(j) j q / ((n − j + 1) p)
        let mut j = k - 1.0;
        let mut term = binomial_pmf(j, n, p, q);
        let mut sum = term;
        for _ in 0..MAX_TERMS {
            if j <= 0.0 || term <= sum * 1e-17 {
                break;
            }
            term *= j * q / ((n - j + 1.0) * p);
            sum += term;
            j -= 1.0;
        }
        (1.0 - sum, sum)
    }
}

/// (p, 1 − p) with P(X ≥ k) = target (`Tail::Lower`) or P(X < k) = target
/// (`Upper`) for X ~ Binomial(n, p), 1 ≤ k ≤ n, 0 < target < 1.
pub fn binomial_quantile(k: f64, n: f64, target: f64, tail: Tail) -> (f64, f64) {
    // P(X ≥ k) = I_p(k, n − k + 1): its density in p is the beta density
    let (a, b) = (k, n - k + 1.0);
    unit_quantile(
        |p, q| binomial_tails(k, n, p, q),
        |p, q| beta_prefactor(a, b, p, q) / (p * q),
        a / (a + b),
        target,
        tail,
    )
}

/// The standard normal quantile (Acklam's rational approximation, relative
/// error < 1.2e-9): a starting point, refined by the solvers above.
pub fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let p = p.clamp(1e-300, 1.0 - 1e-16);
    let tail = |q: f64| {
        let r = (-2.0 * q.ln()).sqrt();
        (((((C[0] * r + C[1]) * r + C[2]) * r + C[3]) * r + C[4]) * r + C[5])
            / ((((D[0] * r + D[1]) * r + D[2]) * r + D[3]) * r + 1.0)
    };
    if p < 0.02425 {
        tail(p)
    } else if p > 1.0 - 0.02425 {
        -tail(1.0 - p)
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_gamma_matches_factorials() {
        for n in 1..30u32 {
            let f: f64 = (1..n).map(f64::from).map(f64::ln).sum();
            assert!(
                (ln_gamma(n as f64) - f).abs() < 1e-13 * f.max(1.0),
                "n = {n}"
            );
        }
        // Γ(½) = √π
        assert!((ln_gamma(0.5) - 0.5 * std::f64::consts::PI.ln()).abs() < 1e-14);
    }

    /// The two sides of the Temme switch agree.
    #[test]
    fn temme_meets_the_series() {
        for &x in &[900.0, 950.0, 1000.0, 1060.0, 1120.0] {
            let a = TEMME_FROM;
            // the series/fraction path, just below the switch
            let (ps, qs) = gamma_tails(a - 1e-9, x);
            let (pt, qt) = temme_tails(a, x);
            assert!(
                (ps - pt).abs() <= 1e-9 * ps.min(qs).max(1e-300) + 1e-12,
                "x {x}: {ps} {pt}"
            );
            assert!(
                (qs - qt).abs() <= 1e-9 * ps.min(qs).max(1e-300) + 1e-12,
                "x {x}: {qs} {qt}"
            );
        }
    }

    #[test]
    fn normal_quantile_is_close() {
        assert!((normal_quantile(0.975) - 1.959_963_984_540_054).abs() < 1e-8);
        assert!((normal_quantile(0.025) + 1.959_963_984_540_054).abs() < 1e-8);
    }
}
