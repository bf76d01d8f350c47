//! The statistics the estimators stand on.
//!
//! * [`intervals`]: exact Poisson and binomial intervals, Student's t.
//! * [`incomplete`]: the incomplete gamma and beta functions and their inverses.

pub mod incomplete;
pub mod intervals;
