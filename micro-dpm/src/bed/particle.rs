//! What the event loop, the list builds and the searches read of a
//! particle, packed in one cache line: a neighbour's position, velocity,
//! local time and radius come in one memory read.

use crate::collision::Vec3;

/// A sphere's motion: at its local time `t` (within the flow step, s) it
/// is at `x` (m) and moves at `v` (m/s); `radius`, m.
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone, Copy, PartialEq)]
#[repr(C, align(64))]
pub struct Kin {
    pub x: Vec3,
    pub t: f64,
    pub v: Vec3,
    pub radius: f64,
}

impl Kin {
    /// Where the sphere is at time `t` of the step (straight-line motion).
    #[inline(always)]
    pub fn at(&self, t: f64) -> Vec3 {
        self.x + self.v * (t - self.t)
    }
}
