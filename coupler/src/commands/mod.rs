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

/// `value` as pretty JSON into `path`, its folder made first.
pub fn write_json(path: &std::path::Path, value: &impl serde::Serialize) -> anyhow::Result<()> {
    use anyhow::Context;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let text = serde_json::to_string_pretty(value).expect("plain values serialize");
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}
