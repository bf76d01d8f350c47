//! macro-pbe: population balance solver for aggregation, driven by the
//! kernel the coupler fits. The numerical core is a pure library (no I/O);
//! the bus loop, `replay` and `bench` are in the binary (`src/run.rs`).
//!
//! * [`kernels`]: the collision kernels (docs/model.md §1).
//! * [`grid`]: uniform and geometric grids, and the transfer of integer
//!   classes onto them.
//! * [`scheme`]: the pair tables and the right-hand side of the three methods;
//!   [`cell_average`] and [`fixed_pivot`] hold their birth terms,
//!   [`fast_birth`] the exact discrete one by FFT on long uniform grids,
//!   and [`geometric_birth`] cell average's and fixed pivot's far pairs by
//!   prefix sums on geometric grids.
//! * [`integrate`]: explicit (Tsit45) and implicit (BDF) integration (diffsol).
//! * [`solver`]: advances over each kernel update, checks the state.
//! * [`exact`]: analytic solutions; [`problems`] pairs them with kernels and
//!   starts for the tests and the bench.

pub mod cell_average;
pub mod exact;
pub mod fast_birth;
pub mod fixed_pivot;
pub mod geometric_birth;
pub mod grid;
pub mod integrate;
pub mod kernels;
pub mod problems;
pub mod scheme;
pub mod solver;
