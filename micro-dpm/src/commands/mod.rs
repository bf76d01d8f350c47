//! micro-dpm's commands; the science is in the library.

pub mod bed_start;
pub mod bench;
pub mod list_scenes;
pub mod run;
pub mod snapshot;
pub mod theory;
