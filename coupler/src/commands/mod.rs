//! The coupler's commands: the live run and its recorder, replaying a
//! recording into a live solver, reports, the study's table, benches.

pub mod accuracy;
pub mod bench;
pub mod enduring_contacts;
pub mod info;
pub mod live;
pub mod out_dir;
pub mod play;
pub mod policies;
pub mod refeed;
pub mod report;
pub mod resume;
pub mod table;
