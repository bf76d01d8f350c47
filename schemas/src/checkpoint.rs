//! Checkpoints: what each process writes at a window boundary so that a
//! killed run resumes there (`coupler live --resume DIR`).
//!
//! In the run's folder:
//!
//! ```text
//! checkpoints/w000012/micro.ckpt    the micro side after 12 windows
//!                     macro.ckpt    the PBE after 12 kernel updates
//!                     coupler.ckpt  the coupler after 12 windows fitted and answered
//! checkpoints/w000000/...           before the first window: the micro side's
//!                                   file is replaced at each warm-up checkpoint
//! ```
//!
//! A boundary is *complete* when all three files are there. Each file is
//! written under a temporary name, synced and renamed, so a file that
//! exists is whole: a process killed while writing leaves only the
//! temporary, which is never read. Each process's state is a pure function
//! of its scene and of what it received, so three files of one boundary,
//! written at different moments, still form one consistent cut.
//!
//! A file holds the [`Checkpoint`] header (format, scene hash, boundary,
//! the messages published so far on each channel: where the recording is
//! cut and the sequence numbers go on) and the process's own state, in
//! postcard, behind the length and CRC-32 of the two (crc32fast). A file
//! whose length or checksum does not match is damaged: refused by name,
//! never decoded, and a resume falls back to an earlier boundary.
//!
//! ```text
//! "FBAGGCK\0"  format (postcard varint)  length (u64 LE)  CRC-32 (u32 LE)  header + state
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize, de::DeserializeOwned};
use thiserror::Error;

use crate::messages::TopicCount;
use crate::topics::Process;

/// Raised when a state's layout changes: a checkpoint of another format is
/// refused, not misread. 2: the bed keeps position, velocity, local time
/// and radius together per particle. 3: the coupler keeps its
/// `until-converged` test. 4: kernel updates carry the efficiency's size
/// exponent, and the coupler its `k0_size` choice. 5: every file carries
/// the length and CRC-32 of its contents. 6: kernel updates carry the
/// collision kernel's power and scale. 7: the well-mixed process carries
/// its collision kernel's power (a format-6 file reads as the shear
/// kernel's, the only one it could have run: [`added_in`]).
pub const FORMAT: u32 = 7;
/// The oldest format read: a later format that only adds fields reads
/// the files of the formats since, each added field as it was before it
/// existed ([`added_in`]), so that a change to one state does not strand
/// another's parked runs (a `coupler table` catalogue row).
pub const OLDEST_READ: u32 = 6;

thread_local! {
    /// The format of the file whose state this thread is decoding.
    static DECODING: std::cell::Cell<u32> = const { std::cell::Cell::new(FORMAT) };
}

/// Decodes with [`added_in`] told the file's format.
fn decoding<T>(format: u32, decode: impl FnOnce() -> T) -> T {
    let before = DECODING.with(|d| d.replace(format));
    let out = decode();
    DECODING.with(|d| d.set(before));
    out
}

/// For `#[serde(deserialize_with)]` on a state field added in `format`:
/// in a checkpoint file of an older format the field is not there, and
/// reads as `before` gives it, without taking a byte; otherwise (a newer
/// file, or any decoding outside a checkpoint) it is read as written.
pub fn added_in<'de, D, T>(format: u32, d: D, before: impl FnOnce() -> T) -> Result<T, D::Error>
where
    D: serde::Deserializer<'de>,
    T: Deserialize<'de>,
{
    if DECODING.with(|c| c.get()) < format {
        Ok(before())
    } else {
        T::deserialize(d)
    }
}
const MAGIC: &[u8; 8] = b"FBAGGCK\0";
/// The folder of a run's checkpoints, inside the run's folder.
pub const DIR_NAME: &str = "checkpoints";
/// Complete boundaries kept; older ones are removed.
pub const KEEP: usize = 2;

/// What every checkpoint file starts with: enough to cut the recording
/// and continue the sequence numbers without reading the state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub format: u32,
    pub process: String,
    /// [`scene_hash`] of the scene the run was started with.
    pub scene_hash: u64,
    /// Statistics windows completed before this boundary.
    pub windows_done: u32,
    /// The process's sim time at the boundary, s.
    pub t_s: f64,
    /// Messages published so far on each of the process's channels.
    pub published: Vec<TopicCount>,
}

impl Header {
    /// Messages published on `topic` before the boundary.
    pub fn published_on(&self, topic: &str) -> u64 {
        self.published
            .iter()
            .find(|c| c.topic == topic)
            .map_or(0, |c| c.count)
    }
}

/// One process's checkpoint: the header, then the state.
#[derive(Debug, Clone)]
pub struct Checkpoint<T> {
    pub header: Header,
    pub state: T,
}

impl<T> std::ops::Deref for Checkpoint<T> {
    type Target = Header;
    fn deref(&self) -> &Header {
        &self.header
    }
}

#[derive(Debug, Error)]
pub enum CheckpointError {
    #[error("{path}: {detail}")]
    Io { path: PathBuf, detail: String },
    #[error(
        "{path}: not a checkpoint this version can read ({detail}); resume with the binaries that wrote it, or start the run again"
    )]
    Format { path: PathBuf, detail: String },
    #[error(
        "{path}: not a checkpoint (it does not begin as one: another kind of file, or its first bytes damaged): give a checkpoint file (a boundary's micro.ckpt, a table's <scene>.ckpt), a boundary folder or a run's folder"
    )]
    NotCheckpoint { path: PathBuf },
    #[error(
        "{dir}: no complete checkpoint (a boundary with micro.ckpt, macro.ckpt and coupler.ckpt); nothing to resume from: start the run again"
    )]
    NoComplete { dir: PathBuf },
    #[error("{path}: {detail}")]
    Mismatch { path: PathBuf, detail: String },
    #[error(
        "{path}: damaged checkpoint ({detail}); it is not used: a resume takes an earlier boundary, or start the run again"
    )]
    Damaged { path: PathBuf, detail: String },
}

/// FNV-1a of the scene text: a resumed run must read the scene it began with.
pub fn scene_hash(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// The folder of the boundary after `windows_done` windows.
pub fn boundary_dir(checkpoints: &Path, windows_done: u32) -> PathBuf {
    checkpoints.join(format!("w{windows_done:06}"))
}

/// The file of `process`'s checkpoint in a boundary folder.
pub fn file_name(process: Process) -> &'static str {
    match process {
        Process::Micro => "micro.ckpt",
        Process::Macro => "macro.ckpt",
        Process::Coupler => "coupler.ckpt",
    }
}

/// The boundary a folder name stands for (`w000012` → 12).
fn boundary_of(path: &Path) -> Option<u32> {
    let name = path.file_name()?.to_str()?;
    let digits = name.strip_prefix('w')?;
    (digits.len() == 6).then(|| digits.parse().ok())?
}

fn io(path: &Path, e: impl std::fmt::Display) -> CheckpointError {
    CheckpointError::Io {
        path: path.to_owned(),
        detail: format!("{e}{}", crate::disk_space_note(path)),
    }
}

/// Writes `header` and `state` for `process` into the boundary's folder: a
/// temporary file, synced, then renamed (the folder synced too). Returns
/// the path.
pub fn write<T: Serialize + ?Sized>(
    checkpoints: &Path,
    process: Process,
    header: &Header,
    state: &T,
) -> Result<PathBuf, CheckpointError> {
    let dir = boundary_dir(checkpoints, header.windows_done);
    std::fs::create_dir_all(&dir).map_err(|e| io(&dir, e))?;
    let path = dir.join(file_name(process));
    write_file(&path, header, state)?;
    Ok(path)
}

/// Writes `header` and `state` to `path` (whose folder exists): under the
/// temporary name `path.tmp`, synced, then renamed over `path`.
pub fn write_file<T: Serialize + ?Sized>(
    path: &Path,
    header: &Header,
    state: &T,
) -> Result<(), CheckpointError> {
    use std::io::Write;
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let path = path.to_owned();
    let bytes = encode_file(header, state).map_err(|e| io(&path, e))?;
    let mut f = std::fs::File::create(&tmp).map_err(|e| io(&tmp, e))?;
    // tests stretch the write to kill a process inside it
    let stall_ms: u64 = std::env::var("FBAGG_TEST_CHECKPOINT_STALL_MS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    let half = if stall_ms > 0 { bytes.len() / 2 } else { 0 };
    f.write_all(&bytes[..half]).map_err(|e| io(&tmp, e))?;
    if stall_ms > 0 {
        f.flush().map_err(|e| io(&tmp, e))?;
        std::thread::sleep(std::time::Duration::from_millis(stall_ms));
    }
    f.write_all(&bytes[half..]).map_err(|e| io(&tmp, e))?;
    f.sync_all().map_err(|e| io(&tmp, e))?;
    drop(f);
    std::fs::rename(&tmp, &path).map_err(|e| io(&path, e))?;
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// The CRC-32 of `state`'s bytes as a checkpoint file holds them (after
/// its header): a digest of the state alone, the same whatever the
/// file's format or header.
pub fn state_crc32<T: Serialize + ?Sized>(state: &T) -> Result<u32, postcard::Error> {
    Ok(crc32fast::hash(&postcard::to_stdvec(state)?))
}

/// The bytes of a checkpoint file: magic, the header's format, the length and CRC-32 of
/// the contents, then the contents (header and state in postcard).
fn encode_file<T: Serialize + ?Sized>(
    header: &Header,
    state: &T,
) -> Result<Vec<u8>, postcard::Error> {
    let mut body = postcard::to_stdvec(header)?;
    body.extend(postcard::to_stdvec(state)?);
    let mut bytes = MAGIC.to_vec();
    bytes.extend(postcard::to_stdvec(&header.format)?);
    bytes.extend((body.len() as u64).to_le_bytes());
    bytes.extend(crc32fast::hash(&body).to_le_bytes());
    bytes.extend(body);
    Ok(bytes)
}

/// The contents of a checkpoint file's bytes, checked: magic, format,
/// length and checksum. Nothing of the contents is decoded before the
/// checksum holds, so a damaged file cannot make a decoder allocate a
/// length it read, or misread.
fn checked_body<'a>(path: &Path, bytes: &'a [u8]) -> Result<(u32, &'a [u8]), CheckpointError> {
    let format = |detail: String| CheckpointError::Format {
        path: path.to_owned(),
        detail,
    };
    let damaged = |detail: String| CheckpointError::Damaged {
        path: path.to_owned(),
        detail,
    };
    let rest =
        bytes
            .strip_prefix(MAGIC.as_slice())
            .ok_or_else(|| CheckpointError::NotCheckpoint {
                path: path.to_owned(),
            })?;
    // the format comes first, so that another layout is named as such
    let (version, rest) =
        postcard::take_from_bytes::<u32>(rest).map_err(|e| format(e.to_string()))?;
    if !(OLDEST_READ..=FORMAT).contains(&version) {
        return Err(format(format!(
            "format {version}, this version reads {OLDEST_READ} to {FORMAT}"
        )));
    }
    if rest.len() < 12 {
        return Err(damaged(format!(
            "cut short: {} bytes, not even its length and checksum",
            bytes.len()
        )));
    }
    let (len, rest) = rest.split_at(8);
    let (crc, body) = rest.split_at(4);
    let len = u64::from_le_bytes(len.try_into().expect("8 bytes"));
    let crc = u32::from_le_bytes(crc.try_into().expect("4 bytes"));
    if body.len() as u64 != len {
        return Err(damaged(format!(
            "its contents are {} bytes, its header says {len}{}",
            body.len(),
            if (body.len() as u64) < len {
                ": cut short"
            } else {
                ""
            }
        )));
    }
    let actual = crc32fast::hash(body);
    if actual != crc {
        return Err(damaged(format!(
            "CRC-32 {actual:08x} of its contents, {crc:08x} written"
        )));
    }
    Ok((version, body))
}

/// Checks that the three files of the boundary folder `boundary` are whole
/// (length and checksum) and of the scene `scene_hash`, decoding their
/// headers only. The first that is not is named.
pub fn verify(boundary: &Path, scene_hash: u64) -> Result<(), CheckpointError> {
    for p in Process::ALL {
        read_parts(boundary, p, scene_hash)?;
    }
    Ok(())
}

/// Reads `process`'s checkpoint header of the boundary folder `boundary`
/// (checking its format and that it belongs to the scene `scene_hash`),
/// and the bytes of the state after it.
fn read_parts(
    boundary: &Path,
    process: Process,
    scene_hash: u64,
) -> Result<(Header, Vec<u8>, PathBuf), CheckpointError> {
    read_file_parts(&boundary.join(file_name(process)), Some(scene_hash))
}

/// The header and the state's bytes of the file `path`; with
/// `scene_hash`, the header must be of that scene.
fn read_file_parts(
    path: &Path,
    scene_hash: Option<u64>,
) -> Result<(Header, Vec<u8>, PathBuf), CheckpointError> {
    let path = path.to_owned();
    let bytes = crate::read_input_file(&path).map_err(|e| io(&path, e))?;
    let (version, body) = checked_body(&path, &bytes)?;
    let format = |detail: String| CheckpointError::Format {
        path: path.clone(),
        detail,
    };
    let (header, rest) =
        postcard::take_from_bytes::<Header>(body).map_err(|e| format(e.to_string()))?;
    // the format outside the checksum must be the one inside it
    if header.format != version {
        return Err(CheckpointError::Damaged {
            path,
            detail: format!(
                "format {version} before its checksum, {} inside",
                header.format
            ),
        });
    }
    if scene_hash.is_some_and(|h| h != header.scene_hash) {
        return Err(CheckpointError::Mismatch {
            path,
            detail: "written for another scene than the run folder's scene.toml (was it edited?); put the scene back, or start the run again".into(),
        });
    }
    Ok((header, rest.to_vec(), path))
}

/// Reads `process`'s checkpoint header alone (see [`read`]).
pub fn read_header(
    boundary: &Path,
    process: Process,
    scene_hash: u64,
) -> Result<Header, CheckpointError> {
    read_parts(boundary, process, scene_hash).map(|(h, _, _)| h)
}

/// Reads `process`'s checkpoint of the boundary folder `boundary`, checking
/// its format and that it belongs to the scene `scene_hash`.
pub fn read<T: DeserializeOwned>(
    boundary: &Path,
    process: Process,
    scene_hash: u64,
) -> Result<Checkpoint<T>, CheckpointError> {
    read_file(&boundary.join(file_name(process)), scene_hash)
}

/// [`read`] of the file `path` (one written by [`write_file`]).
pub fn read_file<T: DeserializeOwned>(
    path: &Path,
    scene_hash: u64,
) -> Result<Checkpoint<T>, CheckpointError> {
    let (header, rest, path) = read_file_parts(path, Some(scene_hash))?;
    let state = decoding(header.format, || postcard::from_bytes(&rest)).map_err(|e| {
        CheckpointError::Format {
            path,
            detail: e.to_string(),
        }
    })?;
    Ok(Checkpoint { header, state })
}

/// The checkpoint file `path` (any scene's), read once: its header, and
/// its state decoded by `decode`, which picks the state's type from the
/// header (a reader that checks the state against its scene itself:
/// `micro-dpm bench --from` compares the bed's parameters; a `coupler
/// table` checkpoint's hash also covers the table's time options, which the
/// bench does not have). `decode` returns `Err(detail)` for a header it
/// does not read.
pub fn read_file_any_scene<T>(
    path: &Path,
    decode: impl FnOnce(&Header, &[u8]) -> Result<T, String>,
) -> Result<Checkpoint<T>, CheckpointError> {
    let (header, rest, path) = read_file_parts(path, None)?;
    let state = decoding(header.format, || decode(&header, &rest))
        .map_err(|detail| CheckpointError::Mismatch { path, detail })?;
    Ok(Checkpoint { header, state })
}

/// Decodes a state's bytes as `T` (for [`read_file_any_scene`]).
pub fn decode_state<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, String> {
    postcard::from_bytes(bytes).map_err(|e| format!("the state does not decode: {e}"))
}

/// The complete boundaries under `checkpoints`, oldest first.
pub fn complete(checkpoints: &Path) -> Vec<(u32, PathBuf)> {
    let Ok(entries) = std::fs::read_dir(checkpoints) else {
        return Vec::new();
    };
    let mut found: Vec<(u32, PathBuf)> = entries
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter_map(|p| boundary_of(&p).map(|w| (w, p)))
        .filter(|(_, p)| Process::ALL.iter().all(|&q| p.join(file_name(q)).is_file()))
        .collect();
    found.sort();
    found
}

/// The boundary to resume from: `path` itself when it is a complete
/// boundary folder (`…/checkpoints/w000012`), else the latest complete one
/// in `path` (a checkpoints folder) or in `path/checkpoints` (a run folder).
pub fn resolve(path: &Path) -> Result<(u32, PathBuf), CheckpointError> {
    if let Some(w) = boundary_of(path) {
        return if Process::ALL
            .iter()
            .all(|&q| path.join(file_name(q)).is_file())
        {
            Ok((w, path.to_owned()))
        } else {
            Err(CheckpointError::NoComplete {
                dir: path.to_owned(),
            })
        };
    }
    let dir = if path.join(DIR_NAME).is_dir() {
        path.join(DIR_NAME)
    } else {
        path.to_owned()
    };
    complete(&dir)
        .pop()
        .ok_or(CheckpointError::NoComplete { dir })
}

/// Removes the boundaries older than the [`KEEP`] newest complete ones
/// (complete or not: an older incomplete one can never complete). Boundaries
/// after the newest complete one are being written and stay.
pub fn prune(checkpoints: &Path) {
    let done = complete(checkpoints);
    let Some((oldest_kept, _)) = done.iter().rev().nth(KEEP - 1) else {
        return;
    };
    let Ok(entries) = std::fs::read_dir(checkpoints) else {
        return;
    };
    for p in entries.filter_map(|e| e.ok()).map(|e| e.path()) {
        if boundary_of(&p).is_some_and(|w| w < *oldest_kept) {
            let _ = std::fs::remove_dir_all(&p);
        }
    }
}

/// Removes the boundaries after the newest complete one, for a run that has
/// finished: nothing will complete them any more (the macro side's after
/// the micro side stopped under `until-converged`).
pub fn remove_unfinished(checkpoints: &Path) {
    let newest = complete(checkpoints).last().map(|(w, _)| *w);
    let Ok(entries) = std::fs::read_dir(checkpoints) else {
        return;
    };
    for p in entries.filter_map(|e| e.ok()).map(|e| e.path()) {
        if boundary_of(&p).is_some_and(|w| newest.is_none_or(|n| w > n)) {
            let _ = std::fs::remove_dir_all(&p);
        }
    }
}

/// A process's checkpoints: where they go (none without `--checkpoints`
/// or `--resume`) and, when resuming, the one it starts from.
pub struct Checkpointer<T> {
    dir: Option<PathBuf>,
    process: Process,
    scene_hash: u64,
    /// The checkpoint resumed from (taken by the process as it starts).
    pub resumed: Option<Checkpoint<T>>,
    /// Its boundary's folder name (`w000012`), for messages.
    pub resumed_from: Option<String>,
}

impl<T: Serialize + DeserializeOwned> Checkpointer<T> {
    /// From the `--checkpoints DIR` and `--resume PATH` options (see
    /// [`resolve`]); resuming without `--checkpoints` goes on writing into
    /// the folder resumed from.
    pub fn open(
        process: Process,
        checkpoints: Option<PathBuf>,
        resume: Option<PathBuf>,
        scene_text: &str,
    ) -> Result<Self, CheckpointError> {
        let scene_hash = scene_hash(scene_text);
        let mut me = Checkpointer {
            dir: checkpoints,
            process,
            scene_hash,
            resumed: None,
            resumed_from: None,
        };
        if let Some(path) = resume {
            let (_, boundary) = resolve(&path)?;
            me.resumed = Some(read(&boundary, process, scene_hash)?);
            me.resumed_from = boundary
                .file_name()
                .map(|n| n.to_string_lossy().into_owned());
            if me.dir.is_none() {
                me.dir = boundary.parent().map(Path::to_owned);
            }
        }
        Ok(me)
    }

    /// Whether checkpoints are written at all.
    pub fn enabled(&self) -> bool {
        self.dir.is_some()
    }

    /// Writes the checkpoint of boundary `windows_done`. A failure (a full
    /// disk) is said on stderr and the run goes on: a resume would start
    /// from an earlier boundary. Returns whether it was written.
    pub fn write<S: Serialize + ?Sized>(
        &self,
        windows_done: u32,
        t_s: f64,
        published: Vec<TopicCount>,
        state: &S,
    ) -> bool {
        let Some(dir) = &self.dir else { return false };
        let header = Header {
            format: FORMAT,
            process: self.process.name().to_owned(),
            scene_hash: self.scene_hash,
            windows_done,
            t_s,
            published,
        };
        match write(dir, self.process, &header, state) {
            Ok(_) => true,
            Err(e) => {
                eprintln!(
                    "{}: checkpoint after {windows_done} windows not written, the run goes on: {e}",
                    self.process.name()
                );
                false
            }
        }
    }

    /// The checkpoints folder, if any.
    pub fn dir(&self) -> Option<&Path> {
        self.dir.as_deref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(windows_done: u32) -> Header {
        Header {
            format: FORMAT,
            process: "micro-dpm".into(),
            scene_hash: 7,
            windows_done,
            t_s: 1.5,
            published: vec![TopicCount {
                topic: "/micro/stats".into(),
                count: 3,
            }],
        }
    }

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("fbagg-ckpt-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn boundaries_in(d: &Path) -> Vec<u32> {
        let mut w: Vec<u32> = std::fs::read_dir(d)
            .unwrap()
            .filter_map(|e| boundary_of(&e.unwrap().path()))
            .collect();
        w.sort();
        w
    }

    /// A state comes back bit for bit; another scene's or format's is refused.
    #[test]
    fn a_checkpoint_reads_back_exactly_and_only_for_its_scene() {
        let d = scratch("roundtrip");
        let state = vec![0.1, f64::MIN_POSITIVE, -0.0, 1e300];
        write(&d, Process::Micro, &header(3), &state).unwrap();
        let back: Checkpoint<Vec<f64>> = read(&boundary_dir(&d, 3), Process::Micro, 7).unwrap();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&back.state), bits(&state));
        assert_eq!(back.published_on("/micro/stats"), 3);
        let other = read::<Vec<f64>>(&boundary_dir(&d, 3), Process::Micro, 8).unwrap_err();
        assert!(other.to_string().contains("another scene"), "{other}");
        let mut newer = header(4);
        newer.format = FORMAT + 1;
        write(&d, Process::Micro, &newer, &state).unwrap();
        let e = read::<Vec<f64>>(&boundary_dir(&d, 4), Process::Micro, 7).unwrap_err();
        assert!(
            e.to_string().contains(&format!(
                "format {}, this version reads {OLDEST_READ} to {FORMAT}",
                FORMAT + 1
            )),
            "{e}"
        );
        let mut older = header(5);
        older.format = OLDEST_READ - 1;
        write(&d, Process::Micro, &older, &state).unwrap();
        let e = read::<Vec<f64>>(&boundary_dir(&d, 5), Process::Micro, 7).unwrap_err();
        assert!(
            e.to_string()
                .contains(&format!("format {}, this version", OLDEST_READ - 1)),
            "{e}"
        );
        std::fs::remove_dir_all(&d).unwrap();
    }

    /// A state of the format before a field was added (written without
    /// it) reads with the field as it was before; one of the format since,
    /// with the field as written; the field after it is read right in both.
    #[test]
    fn a_field_added_in_a_format_reads_from_older_files_as_before() {
        #[derive(Serialize, Deserialize, Debug, PartialEq)]
        struct Before {
            x: f64,
            after: u32,
        }
        #[derive(Serialize, Deserialize, Debug, PartialEq)]
        struct Now {
            x: f64,
            #[serde(deserialize_with = "power")]
            power: f64,
            after: u32,
        }
        fn power<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
            added_in(FORMAT, d, || 3.0)
        }
        let d = scratch("added-field");
        let mut old = header(1);
        old.format = FORMAT - 1;
        let before = Before { x: 0.5, after: 9 };
        write(&d, Process::Micro, &old, &before).unwrap();
        let back: Checkpoint<Now> = read(&boundary_dir(&d, 1), Process::Micro, 7).unwrap();
        let want = Now {
            x: 0.5,
            power: 3.0,
            after: 9,
        };
        assert_eq!(back.state, want);
        let now = Now { power: 2.0, ..want };
        write(&d, Process::Micro, &header(2), &now).unwrap();
        let back: Checkpoint<Now> = read(&boundary_dir(&d, 2), Process::Micro, 7).unwrap();
        assert_eq!(back.state, now);
        // outside a checkpoint's decoding the field is always read
        let bytes = postcard::to_stdvec(&now).unwrap();
        assert_eq!(postcard::from_bytes::<Now>(&bytes).unwrap(), now);
        std::fs::remove_dir_all(&d).unwrap();
    }

    /// Every single-bit flip of a checkpoint file, at every byte, and every
    /// cut of it short, is refused (damaged, or another format or scene),
    /// never decoded into another state and never a panic.
    #[test]
    fn every_flipped_bit_and_every_cut_is_refused() {
        let d = scratch("damage");
        // a state with lengths inside (vectors of vectors, a string): the
        // fields a damaged file could make a decoder allocate from
        let state: (Vec<Vec<f64>>, String, u64) = (
            vec![vec![0.25, -1.5], vec![], vec![3.0; 7]],
            "bed".into(),
            u64::MAX - 3,
        );
        write(&d, Process::Micro, &header(5), &state).unwrap();
        let path = boundary_dir(&d, 5).join(file_name(Process::Micro));
        let good = std::fs::read(&path).unwrap();
        let back: Checkpoint<(Vec<Vec<f64>>, String, u64)> =
            read(&boundary_dir(&d, 5), Process::Micro, 7).unwrap();
        assert_eq!(back.state, state);
        let refused = |bytes: &[u8], what: &str| {
            std::fs::write(&path, bytes).unwrap();
            let r = std::panic::catch_unwind(|| {
                read::<(Vec<Vec<f64>>, String, u64)>(&boundary_dir(&d, 5), Process::Micro, 7)
                    .map(|_| ())
            });
            match r {
                Ok(Err(
                    CheckpointError::Damaged { .. }
                    | CheckpointError::NotCheckpoint { .. }
                    | CheckpointError::Format { .. }
                    | CheckpointError::Mismatch { .. },
                )) => {}
                Ok(Err(e)) => panic!("{what}: refused as {e}"),
                Ok(Ok(())) => panic!("{what}: read as a checkpoint"),
                Err(_) => panic!("{what}: panicked"),
            }
        };
        for at in 0..good.len() {
            for bit in 0..8 {
                let mut bad = good.clone();
                bad[at] ^= 1 << bit;
                refused(&bad, &format!("bit {bit} of byte {at}"));
            }
        }
        for len in 0..good.len() {
            refused(&good[..len], &format!("cut to {len} bytes"));
        }
        // and one byte too many
        let mut long = good.clone();
        long.push(0);
        refused(&long, "one byte appended");
        // the damage is named as such
        let mut bad = good.clone();
        *bad.last_mut().unwrap() ^= 0x10;
        std::fs::write(&path, &bad).unwrap();
        let e = read::<(Vec<Vec<f64>>, String, u64)>(&boundary_dir(&d, 5), Process::Micro, 7)
            .unwrap_err();
        assert!(
            matches!(e, CheckpointError::Damaged { .. }) && e.to_string().contains("CRC-32"),
            "{e}"
        );
        std::fs::remove_dir_all(&d).unwrap();
    }

    /// Only boundaries with all three files count; a temporary (a write
    /// cut short) does not; pruning keeps the newest complete ones and
    /// everything after them.
    #[test]
    fn completeness_and_pruning() {
        let d = scratch("prune");
        for w in [2, 4, 6, 8] {
            for p in Process::ALL {
                write(&d, p, &header(w), &vec![w as f64]).unwrap();
            }
        }
        // boundary 10: the coupler's file is only a temporary
        for p in [Process::Micro, Process::Macro] {
            write(&d, p, &header(10), &Vec::<f64>::new()).unwrap();
        }
        std::fs::write(boundary_dir(&d, 10).join("coupler.ckpt.tmp"), b"half").unwrap();
        assert_eq!(resolve(&d).unwrap().0, 8);
        assert!(resolve(&boundary_dir(&d, 10)).is_err());
        assert_eq!(resolve(&boundary_dir(&d, 4)).unwrap().0, 4);
        prune(&d);
        assert_eq!(boundaries_in(&d), vec![6, 8, 10]);
        // a finished run: boundary 10 will never complete, and goes
        remove_unfinished(&d);
        assert_eq!(boundaries_in(&d), vec![6, 8]);
        assert!(matches!(
            resolve(&scratch("empty")),
            Err(CheckpointError::NoComplete { .. })
        ));
        std::fs::remove_dir_all(&d).unwrap();
    }
}
