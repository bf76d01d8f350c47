//! The contract between the three processes of the co-simulation.
//!
//! * [`messages`]: every message type exchanged (defined once, used by all).
//! * [`topics`]: the channel table: names, who publishes, who must subscribe.
//! * [`bus`]: iceoryx2 plumbing; one function opens each service so that every
//!   process uses the same settings.
//! * [`jsonschema`]: JSON schemas for MCAP channels, in the subset Foxglove reads.
//! * [`recording`]: the MCAP recorder (sink trait, file sink on a writer thread,
//!   memory sink for tests) and [`reader`], which turns a recording back into
//!   typed messages.
//! * [`scene`]: the scene file every process reads.
//! * [`checkpoint`]: the state files a killed run resumes from.
//! * [`exposure`]: the pair exposures ∫N_i N_j dt reconstructed from a window.
//! * [`terminal`]: paths and messages with their control characters escaped.

pub mod bed_spec;
pub mod bus;
pub mod chart;
pub mod checkpoint;
pub mod cli;
pub mod cpu_time;
pub mod criteria;
pub mod exposure;
pub mod foxglove;
pub mod foxglove_layout;
pub mod jsonschema;
pub mod lifecycle;
pub mod messages;
pub mod reader;
pub mod recording;
pub mod scene;
pub mod signals;
pub mod terminal;
pub mod topics;

/// The version and the build's git commit, e.g. `0.1.0 (commit 3d84c22a1b2c)`:
/// what every `--version` prints and every recording's `run` metadata names.
pub const VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (commit ",
    env!("FBAGG_COMMIT"),
    ")"
);

/// Wall clock in nanoseconds since the Unix epoch.
pub fn wall_clock_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// Simulation time in seconds to the nanoseconds used for MCAP `log_time`.
pub fn sim_time_ns(t_s: f64) -> u64 {
    (t_s.max(0.0) * 1e9).round() as u64
}

/// Reads a whole input file (a scene, a recording), refusing what is not a
/// regular file: a named FIFO would otherwise block the reader forever (it
/// is opened without blocking, then checked), a device read without end.
pub fn read_input_file(path: &std::path::Path) -> std::io::Result<Vec<u8>> {
    use std::io::Read;
    use std::os::unix::fs::OpenOptionsExt;
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)?;
    let meta = file.metadata()?;
    if !meta.is_file() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "not a regular file (a folder, FIFO or device); give the path of a file",
        ));
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    file.read_to_end(&mut bytes)?;
    Ok(bytes)
}

/// An error and its causes, joined by ": " (mcap's and zstd's errors hide
/// the one that matters, "No space left on device", in their sources).
pub fn error_chain(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let c_text = c.to_string();
        if !text.contains(&c_text) {
            text.push_str(": ");
            text.push_str(&c_text);
        }
        cause = c.source();
    }
    text
}

/// ", with N MB free on the disk holding PATH" for a write error's message
/// (a full disk says only "No space left on device"), or nothing when the
/// disk cannot be asked.
pub fn disk_space_note(path: &std::path::Path) -> String {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(std::path::Path::new("."));
    let Ok(c) = std::ffi::CString::new(dir.as_os_str().as_encoded_bytes()) else {
        return String::new();
    };
    // SAFETY: statvfs(3) fills the struct it is given; all-zero is valid.
    let mut v: libc::statvfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statvfs(c.as_ptr(), &mut v) } != 0 {
        return String::new();
    }
    let free_mb = v.f_bavail as f64 * v.f_frsize as f64 / 1e6;
    format!(
        " ({free_mb:.0} MB free on the disk holding {})",
        dir.display()
    )
}

/// Why [`lock_exclusive`] did not get its lock.
#[derive(Debug)]
pub enum LockError {
    /// Another process holds it; the pid it wrote, if readable.
    Held(String),
    Io(std::io::Error),
}

/// An exclusive `flock` on `path` (created if need be) with this process's
/// pid written in it, held for as long as the file is open: a lock that
/// goes with its process however it ends.
pub fn lock_exclusive(path: &std::path::Path) -> Result<std::fs::File, LockError> {
    use std::io::{Read, Seek, Write};
    use std::os::unix::io::AsRawFd;
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .map_err(LockError::Io)?;
    // SAFETY: flock(2) on a descriptor this function owns.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        let mut pid = String::new();
        let _ = file.read_to_string(&mut pid);
        return Err(LockError::Held(pid.trim().to_owned()));
    }
    file.set_len(0).map_err(LockError::Io)?;
    file.rewind().map_err(LockError::Io)?;
    write!(file, "{}", std::process::id()).map_err(LockError::Io)?;
    Ok(file)
}
