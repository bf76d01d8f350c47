//! What the coupler estimates from the micro side's counts.
//!
//! * [`tally`]: cumulative per-pair counts and exposures.
//! * [`eta_fit`]: the bed parameter η, least squares [T5.6, T5.7] and Poisson ML.
//! * [`efficiency`]: the aggregation efficiency K0.
//! * [`size_efficiency`]: the efficiency as a power of the merged volume.
//! * [`batch_means`]: an interval of η from the window-to-window scatter.
//! * [`collision_models`]: candidate collision kernels (shear, kinetic, power, free) by Poisson ML and AICc.
//! * [`efficiency_models`]: candidate efficiencies per pair (constant, by merged size, per pair) by binomial ML and AICc.
//! * [`rate_fit`]: the study's line, quadratic and exponential fits of the aggregation rate [T6.2].
//! * [`feed`]: the kernel update for a window.
//! * [`comparison`]: macro versus micro class numbers.
//! * [`convergence`]: whether the micro side has told enough (`until-converged`).
//! * [`burst_check`]: whether a burst is what the model predicts (`bursts`).

pub mod batch_means;
pub mod burst_check;
pub mod collision_models;
pub mod comparison;
pub mod convergence;
pub mod efficiency;
pub mod efficiency_models;
pub mod eta_fit;
pub mod feed;
pub mod rate_fit;
pub mod size_efficiency;
pub mod tally;
