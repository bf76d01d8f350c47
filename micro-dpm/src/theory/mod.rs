//! The micro model against exact theory, at any size.
//!
//! * [`shear_box`]: spheres in uniform shear, against Smoluchowski's shear kernel.
//! * [`event_driven`]: event-driven hard spheres in a periodic box (the granular gas).
//! * [`kinetic_theory`]: the collision rates of a hard-sphere mixture (Enskog χ).
//! * [`theory_checks`]: the problems with their exact rates, shared by the tests and `micro-dpm theory`.

pub mod event_driven;
pub mod kinetic_theory;
pub mod shear_box;
pub mod theory_checks;
