//! coupler: turns the micro side's collision counts into the kernel the
//! macro solver runs on, and records everything.
//!
//! Pure numerics (no I/O) here; the process orchestration and the recorder
//! loop are in the binary (`src/live.rs`).
//!
//! * [`tally`]: cumulative per-pair counts and exposures.
//! * [`eta_fit`]: the bed parameter η, least squares [T5.6, T5.7] and Poisson ML.
//! * [`efficiency`]: the aggregation efficiency K0.
//! * [`intervals`]: exact Poisson and binomial intervals, Student's t.
//! * [`incomplete`]: the incomplete gamma and beta functions and their inverses.
//! * [`batch_means`]: an interval of η from the window-to-window scatter.
//! * [`rate_fit`]: the study's line, quadratic and exponential fits of the aggregation rate [T6.2].
//! * [`feed`]: the kernel update for a window.
//! * [`comparison`]: macro versus micro class numbers.
//! * [`synthetic`]: statistics windows of a chosen scale, for benches and tests.

pub mod batch_means;
pub mod comparison;
pub mod efficiency;
pub mod eta_fit;
pub mod feed;
pub mod incomplete;
pub mod intervals;
pub mod rate_fit;
pub mod synthetic;
pub mod tally;
