//! Analytic solutions to test and bench against [docs/model.md §1.2]. Numbers
//! are per unit volume (V_bed = 1); τ = β0 N0 t.

/// Constant kernel β0, discrete, monodisperse start N_1(0) = N0:
/// N_k(t) = N0 (τ/2)^(k−1) / (1 + τ/2)^(k+1).
pub fn constant_discrete(k: u32, n0: f64, beta0: f64, t: f64) -> f64 {
    let h = beta0 * n0 * t / 2.0;
    n0 * h.powi(k as i32 - 1) / (1.0 + h).powi(k as i32 + 1)
}

/// Constant kernel β0, exponential start n0(x) = (N0/x0) e^(−x/x0) (Scott 1968):
/// n(t, x) = 4 N0 / (x0 (τ+2)²) · exp(−2x / (x0 (τ+2))).
pub fn constant_scott(x: f64, n0: f64, x0: f64, beta0: f64, t: f64) -> f64 {
    let tau = beta0 * n0 * t;
    4.0 * n0 / (x0 * (tau + 2.0).powi(2)) * (-2.0 * x / (x0 * (tau + 2.0))).exp()
}

/// Sum kernel β1 (x + y), exponential start (Golovin): with
/// T = 1 − exp(−β1 N0 x0 t),
/// n(t, x) = N0 (1−T) / (x sqrt T) · exp(−(1+T) x/x0) · I1(2 (x/x0) sqrt T).
pub fn sum_golovin(x: f64, n0: f64, x0: f64, beta1: f64, t: f64) -> f64 {
    let tt = 1.0 - (-beta1 * n0 * x0 * t).exp();
    if tt <= 0.0 {
        return n0 / x0 * (-x / x0).exp();
    }
    let s = tt.sqrt();
    let z = 2.0 * x / x0 * s;
    // exp(−(1+T)x/x0) I1(z) = exp(−(1−√T)² x/x0) · e^(−z) I1(z)
    n0 * (1.0 - tt) / (x * s) * (-(1.0 - s).powi(2) * x / x0).exp() * bessel_i1e(z)
}

/// Number density of the exponential start.
pub fn exponential(x: f64, n0: f64, x0: f64) -> f64 {
    n0 / x0 * (-x / x0).exp()
}

/// Sum kernel: μ0(t) = N0 (1 − T).
pub fn sum_mu0(n0: f64, x0: f64, beta1: f64, t: f64) -> f64 {
    n0 * (-beta1 * n0 * x0 * t).exp()
}

/// Product kernel β2 x y before gelation: μ0(t) = μ0(0) − β2 μ1² t / 2 and
/// μ2(t) = μ2(0) / (1 − β2 μ2(0) t); the gel time is t_g = 1/(β2 μ2(0)).
pub fn product_moments(mu0: f64, mu1: f64, mu2: f64, beta2: f64, t: f64) -> (f64, f64) {
    (
        mu0 - beta2 * mu1 * mu1 * t / 2.0,
        mu2 / (1.0 - beta2 * mu2 * t),
    )
}

/// e^(−z) I1(z) for z ≥ 0 (Abramowitz & Stegun 9.8.3–9.8.4, |ε| < 2.2e-7
/// relative), the exponentially scaled modified Bessel function of order 1.
pub fn bessel_i1e(z: f64) -> f64 {
    if z < 3.75 {
        let t = (z / 3.75).powi(2);
        let p = 0.5
            + t * (0.87890594
                + t * (0.51498869
                    + t * (0.15084934 + t * (0.02658733 + t * (0.00301532 + t * 0.00032411)))));
        z * p * (-z).exp()
    } else {
        let t = 3.75 / z;
        let p = 0.39894228
            + t * (-0.03988024
                + t * (-0.00362018
                    + t * (0.00163801
                        + t * (-0.01031555
                            + t * (0.02282967
                                + t * (-0.02895312 + t * (0.01787654 - t * 0.00420059)))))));
        p / z.sqrt()
    }
}

/// ∫_a^b f(x) dx by composite Gauss–Legendre (5 points on each of `pieces`
/// sub-intervals): exact to round-off for the smooth densities above.
pub fn integrate(f: impl Fn(f64) -> f64, a: f64, b: f64, pieces: usize) -> f64 {
    const X: [f64; 5] = [
        0.0,
        -0.5384693101056831,
        0.5384693101056831,
        -0.906179845938664,
        0.906179845938664,
    ];
    const W: [f64; 5] = [
        0.5688888888888889,
        0.47862867049936647,
        0.47862867049936647,
        0.23692688505618908,
        0.23692688505618908,
    ];
    let h = (b - a) / pieces as f64;
    let mut s = 0.0;
    for p in 0..pieces {
        let mid = a + (p as f64 + 0.5) * h;
        for q in 0..5 {
            s += W[q] * f(mid + 0.5 * h * X[q]);
        }
    }
    s * 0.5 * h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bessel_matches_known_values() {
        // I1(1) = 0.565159103992485, I1(5) = 24.33564214245053
        assert!((bessel_i1e(1.0) * 1f64.exp() - 0.565159103992485).abs() < 2e-7);
        assert!((bessel_i1e(5.0) * 5f64.exp() / 24.33564214245053 - 1.0).abs() < 3e-7);
    }

    #[test]
    fn exact_solutions_keep_volume() {
        // μ1 of Scott's and Golovin's solutions stays N0 x0
        let (n0, x0) = (1.0, 1.0);
        for t in [0.0, 1.0, 2.0] {
            let m1 = integrate(|x| x * constant_scott(x, n0, x0, 1.0, t), 0.0, 200.0, 4000);
            assert!((m1 - 1.0).abs() < 1e-9, "Scott t = {t}: {m1}");
            let m1 = integrate(
                |x| x * sum_golovin(x.max(1e-300), n0, x0, 1.0, t),
                1e-12,
                3000.0,
                60000,
            );
            assert!((m1 - 1.0).abs() < 1e-5, "Golovin t = {t}: {m1}");
            let m0 = integrate(
                |x| sum_golovin(x.max(1e-300), n0, x0, 1.0, t),
                1e-12,
                3000.0,
                60000,
            );
            assert!(
                (m0 - sum_mu0(n0, x0, 1.0, t)).abs() < 1e-5,
                "Golovin μ0 t = {t}: {m0}"
            );
        }
    }
}
