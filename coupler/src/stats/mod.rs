//! The statistics the estimators stand on.
//!
//! * [`intervals`]: exact Poisson and binomial intervals, Student's t.
//! * [`incomplete`]: the incomplete gamma and beta functions and their inverses.
//! * [`likelihood`]: AICc, and a profile likelihood's maximum and interval.

pub mod incomplete;
pub mod intervals;
pub mod likelihood;
