//! macro-pbe: population balance solver for aggregation, driven by the
//! kernel the coupler fits. The numerical core is a pure library (no I/O);
//! the bus loop and `replay` are in the binary (`src/run.rs`).
//!
//! * [`kernel`]: the fed kernel β_ij(t) = K0(t) η V0 (i^⅓ + j^⅓)³ / V_bed.
//! * [`discrete`]: the exact discrete (Smoluchowski) right-hand side on
//!   integer classes [T2.3].
//! * [`solver`]: advances the distribution over one kernel update's interval
//!   with an adaptive Dormand–Prince 5(4) and reports a PSD snapshot.

pub mod discrete;
pub mod kernel;
pub mod solver;
