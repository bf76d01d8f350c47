//! The exact discrete aggregation equation on integer classes [T2.3]:
//!
//! ```text
//! dN_k/dt = 1/2 Σ_{i+j=k} β_ij N_i N_j − N_k Σ_j β_kj N_j
//! ```
//!
//! for classes k = 1..C of volume k·V0. Pairs whose sum passes C leave the
//! grid; the volume they carry is integrated as one extra state component so
//! that it can be reported [MODEL.md §1.1, last paragraph].

/// A kernel of the form β_ij(t) = scale(t) · s_ij with the shape s_ij stored
/// once for the grid (upper triangle), so that a right-hand side is one pass
/// over pairs.
#[derive(Debug, Clone)]
pub struct DiscreteRhs {
    classes: usize,
    /// s_ij for 1 ≤ i ≤ j ≤ C, row-major upper triangle.
    shape: Vec<f64>,
}

impl DiscreteRhs {
    pub fn new(classes: usize, shape: impl Fn(usize, usize) -> f64) -> Self {
        let mut s = Vec::with_capacity(classes * (classes + 1) / 2);
        for i in 1..=classes {
            for j in i..=classes {
                s.push(shape(i, j));
            }
        }
        DiscreteRhs { classes, shape: s }
    }

    pub fn classes(&self) -> usize {
        self.classes
    }

    /// State length: C class numbers then the volume lost (in units of V0).
    pub fn state_len(&self) -> usize {
        self.classes + 1
    }

    /// dy/dt for state `y` (y[k-1] = N_k, y[C] = lost volume / V0).
    pub fn eval(&self, scale: f64, y: &[f64], dy: &mut [f64]) {
        let c = self.classes;
        dy.iter_mut().for_each(|d| *d = 0.0);
        if scale == 0.0 {
            return;
        }
        let mut lost = 0.0;
        let mut idx = 0;
        for i in 1..=c {
            let ni = y[i - 1];
            for j in i..=c {
                let s = self.shape[idx];
                idx += 1;
                let nj = y[j - 1];
                // collision rate of the pair of classes (a same-class pair: 1/2 β N_i²)
                let r = if i == j {
                    0.5 * scale * s * ni * ni
                } else {
                    scale * s * ni * nj
                };
                dy[i - 1] -= r;
                dy[j - 1] -= r;
                let k = i + j;
                if k <= c {
                    dy[k - 1] += r;
                } else {
                    lost += r * k as f64;
                }
            }
        }
        dy[c] = lost;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rhs_keeps_volume_including_what_leaves() {
        let rhs = DiscreteRhs::new(6, |i, j| (i + j) as f64);
        let y = [5.0, 4.0, 3.0, 2.0, 1.0, 0.5, 0.0];
        let mut dy = [0.0; 7];
        rhs.eval(0.3, &y, &mut dy);
        let dv: f64 = dy[..6]
            .iter()
            .enumerate()
            .map(|(k, d)| (k + 1) as f64 * d)
            .sum::<f64>()
            + dy[6];
        assert!(dv.abs() < 1e-12, "{dv}");
        // number: each collision removes one particle
        let dn: f64 = dy[..6].iter().sum();
        assert!(dn < 0.0);
    }

    struct Constant(DiscreteRhs, f64);
    impl ode_solvers::System<f64, ode_solvers::DVector<f64>> for Constant {
        fn system(
            &self,
            _t: f64,
            y: &ode_solvers::DVector<f64>,
            dy: &mut ode_solvers::DVector<f64>,
        ) {
            self.0.eval(self.1, y.as_slice(), dy.as_mut_slice());
        }
    }

    /// Constant kernel, monodisperse start [MODEL.md §1.2]:
    /// N_k = N0 (τ/2)^(k−1) / (1 + τ/2)^(k+1), τ = β N0 t. With 400 classes
    /// the mass past the grid at τ = 2 is ~(1/2)^400: the truncation is exact
    /// to round-off, so the error is the integrator's alone.
    #[test]
    fn constant_kernel_matches_the_exact_discrete_solution() {
        let (n0, beta, t) = (1000.0, 2e-3, 1.0);
        let rhs = DiscreteRhs::new(400, |_, _| 1.0);
        let mut y0 = vec![0.0; rhs.state_len()];
        y0[0] = n0;
        let mut st = ode_solvers::Dopri5::new(
            Constant(rhs, beta),
            0.0,
            t,
            t,
            ode_solvers::DVector::from_vec(y0),
            1e-13,
            1e-13,
        );
        st.set_output(ode_solvers::dop_shared::OutputType::Sparse);
        st.integrate().unwrap();
        let y = st.y_out().last().unwrap();
        let h = beta * n0 * t / 2.0;
        let mut worst: f64 = 0.0;
        for k in 1..=30 {
            let exact = n0 * h.powi(k - 1) / (1.0 + h).powi(k + 1);
            worst = worst.max((y[k as usize - 1] - exact).abs() / exact);
        }
        assert!(worst < 1e-10, "largest relative error {worst:e}");
    }
}
