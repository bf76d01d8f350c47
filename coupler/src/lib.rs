//! coupler: turns the micro side's collision counts into the kernel the
//! macro solver runs on, and records everything.
//!
//! Pure numerics (no I/O) here; the process orchestration and the recorder
//! loop are in the binary (`src/commands/live/`).
//!
//! * [`estimators`]: η, K0, the rate fits, the kernel update of a window,
//!   macro against micro.
//! * [`stats`]: exact intervals and the special functions under them.
//! * [`synthetic`]: statistics windows of a chosen scale, for benches and tests.

pub mod estimators;
pub mod stats;
pub mod synthetic;
