//! The kernel fed by the coupler.
//!
//! The coupler fits K(t, x, y) = K0(t) · η (x^⅓ + y^⅓)³ [T2.7, T2.11, T4.4]
//! in m³/s. The solver works with particle *numbers* in the bed, so the rate
//! constant of a class pair is β_ij(t) = K(t, iV0, jV0) / V_bed
//! = K0(t) · η V0 (i^⅓ + j^⅓)³ / V_bed, in 1/s [MODEL.md §1, units].

use schemas::messages::{K0Model, KernelUpdate};

/// The size-independent factor of β over one interval: β_ij(t) = scale(t) · s_ij
/// with s_ij = (i^⅓ + j^⅓)³.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShearKernel {
    pub k0: K0Model,
    pub eta_per_s: f64,
    pub v0_m3: f64,
    pub bed_volume_m3: f64,
}

impl ShearKernel {
    pub fn from_update(update: &KernelUpdate, v0_m3: f64) -> Self {
        ShearKernel {
            k0: update.k0,
            eta_per_s: update.eta_per_s,
            v0_m3,
            bed_volume_m3: update.bed_volume_m3,
        }
    }

    /// K0(t) η V0 / V_bed, 1/s.
    pub fn scale(&self, t_s: f64) -> f64 {
        self.k0.at(t_s) * self.eta_per_s * self.v0_m3 / self.bed_volume_m3
    }
}

/// (i^⅓ + j^⅓)³ for class indices.
pub fn shear_shape(i: usize, j: usize) -> f64 {
    let s = (i as f64).cbrt() + (j as f64).cbrt();
    s * s * s
}
