//! Reads a recording back into typed messages.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::bus::WireHeader;
use crate::topics::{Message, Topic};

#[derive(Debug, Error)]
pub enum ReadError {
    #[error("{path}: cannot read the file: {detail}")]
    Io { path: PathBuf, detail: String },
    #[error("{path}: cannot write the recovered recording: {detail}")]
    Write { path: PathBuf, detail: String },
    #[error("{path}: not a readable MCAP recording: {detail}")]
    Format { path: PathBuf, detail: String },
    #[error(
        "{path}: not a finished MCAP recording: it has no summary section (its writer did not finish: killed or out of disk?); `coupler recover {path}` rewrites what survives"
    )]
    Unfinished { path: PathBuf },
    #[error("{path}: message {sequence} on {topic} does not decode as {schema}: {detail}")]
    Decode {
        path: PathBuf,
        topic: String,
        sequence: u32,
        schema: String,
        detail: String,
    },
}

/// One recorded message, still JSON.
#[derive(Debug, Clone)]
pub struct Entry {
    pub topic: String,
    pub schema_name: String,
    pub message_encoding: String,
    pub header: WireHeader,
    pub json: Vec<u8>,
}

/// A whole recording in memory, messages in file order.
#[derive(Debug, Clone)]
pub struct Recording {
    pub path: PathBuf,
    pub entries: Vec<Entry>,
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    pub attachments: BTreeMap<String, Vec<u8>>,
}

impl Recording {
    /// The scene the run was started with: the `scene.toml` attachment
    /// `coupler live` writes, read and checked (`None`: no such attachment).
    pub fn scene(&self) -> Option<Result<crate::scene::Scene, crate::scene::SceneError>> {
        let label = format!("{} (attached scene.toml)", self.path.display());
        let bytes = self.attachments.get("scene.toml")?;
        Some(match std::str::from_utf8(bytes) {
            Ok(text) => crate::scene::Scene::from_toml(&label, text),
            Err(_) => Err(crate::scene::SceneError {
                file: label,
                message: "the scene attachment is not UTF-8".into(),
            }),
        })
    }

    /// A recording file, or a run's folder: its segments (`run.mcap`,
    /// `run.1.mcap`, …, see [`crate::recording::segments`]) read as one
    /// recording, messages in order, metadata of later segments over
    /// earlier ones (each segment has its own `summary`), attachments of all.
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        if path.is_dir() {
            let files = crate::recording::segments(path);
            if files.is_empty() {
                return Err(ReadError::Io {
                    path: path.to_owned(),
                    detail: "a folder without run.mcap: give a recording file, or a run's folder as `coupler live` writes it".into(),
                });
            }
            let mut all = Recording {
                path: path.to_owned(),
                entries: Vec::new(),
                metadata: BTreeMap::new(),
                attachments: BTreeMap::new(),
            };
            // a segment missing with others after it: the folder is not
            // one recording any more
            if let Some(stray) = crate::recording::stray_segments(path).first() {
                return Err(ReadError::Io {
                    path: path.to_owned(),
                    detail: format!(
                        "segment {} is missing but {} follows it: the folder is not one whole recording (put the segment back, or read the segments one by one)",
                        crate::recording::segment_path(path, files.len()).display(),
                        stray.display()
                    ),
                });
            }
            let scene_of =
                |r: &Recording| r.metadata.get("run").and_then(|m| m.get("scene")).cloned();
            let mut first_scene = None;
            let mut last_sequence: BTreeMap<String, (u64, PathBuf)> = BTreeMap::new();
            for (index, f) in files.iter().enumerate() {
                let r = Self::open_file(f)?;
                let scene = scene_of(&r);
                if index == 0 {
                    first_scene = scene;
                } else if scene.is_some() && scene != first_scene {
                    return Err(ReadError::Io {
                        path: f.clone(),
                        detail: format!(
                            "a segment of another run: its scene is not the one {} was recorded with",
                            files[0].display()
                        ),
                    });
                }
                // every channel's sequence numbers go on from segment to
                // segment: one that comes again is a segment copied in twice
                for e in &r.entries {
                    if let Some((last, at)) = last_sequence.get(&e.topic)
                        && e.header.sequence <= *last
                        && at != f
                    {
                        return Err(ReadError::Io {
                            path: f.clone(),
                            detail: format!(
                                "repeats {} of {} (sequence {} again): a segment duplicated or out of order",
                                e.topic,
                                at.display(),
                                e.header.sequence
                            ),
                        });
                    }
                    last_sequence.insert(e.topic.clone(), (e.header.sequence, f.clone()));
                }
                all.entries.extend(r.entries);
                all.metadata.extend(r.metadata);
                all.attachments.extend(r.attachments);
            }
            return Ok(all);
        }
        Self::open_file(path)
    }

    fn open_file(path: &Path) -> Result<Self, ReadError> {
        let bytes = crate::read_input_file(path).map_err(|e| ReadError::Io {
            path: path.to_owned(),
            detail: e.to_string(),
        })?;
        Self::from_bytes(path, &bytes)
    }

    /// Parses a recording held in memory. Corrupt input can make the mcap
    /// crate panic (seen with mcap 0.26 on a chunk with flipped bytes); that
    /// is caught here and reported as a format error, like any other.
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Self, ReadError> {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(|_| {}));
        let result =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| Self::parse(path, bytes)));
        std::panic::set_hook(previous);
        result.unwrap_or_else(|payload| {
            let detail = payload
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "the MCAP reader gave up".into());
            Err(ReadError::Format {
                path: path.to_owned(),
                detail: format!("corrupt data ({detail})"),
            })
        })
    }

    fn parse(path: &Path, bytes: &[u8]) -> Result<Self, ReadError> {
        let format = |e: &dyn std::fmt::Display| ReadError::Format {
            path: path.to_owned(),
            detail: e.to_string(),
        };
        check_record_lengths(bytes).map_err(|e| format(&e))?;
        let summary = mcap::Summary::read(bytes)
            .map_err(|e| format(&e))?
            .ok_or_else(|| ReadError::Unfinished {
                path: path.to_owned(),
            })?;
        let mut metadata = BTreeMap::new();
        for idx in &summary.metadata_indexes {
            let m = mcap::read::metadata(bytes, idx).map_err(|e| format(&e))?;
            metadata.insert(m.name, m.metadata);
        }
        let mut attachments = BTreeMap::new();
        for idx in &summary.attachment_indexes {
            let a = mcap::read::attachment(bytes, idx).map_err(|e| format(&e))?;
            attachments.insert(a.name, a.data.into_owned());
        }
        let mut entries = Vec::new();
        for m in mcap::MessageStream::new(bytes).map_err(|e| format(&e))? {
            let m = m.map_err(|e| format(&e))?;
            entries.push(Entry {
                topic: m.channel.topic.clone(),
                schema_name: m
                    .channel
                    .schema
                    .as_ref()
                    .map(|s| s.name.clone())
                    .unwrap_or_default(),
                message_encoding: m.channel.message_encoding.clone(),
                header: WireHeader {
                    sequence: m.sequence as u64,
                    log_time_ns: m.log_time,
                    publish_time_ns: m.publish_time,
                },
                json: m.data.into_owned(),
            });
        }
        Ok(Recording {
            path: path.to_owned(),
            entries,
            metadata,
            attachments,
        })
    }

    /// Every message of `topic`, decoded, in recorded order.
    pub fn messages<M: Message>(&self, topic: Topic<M>) -> Result<Vec<(WireHeader, M)>, ReadError> {
        self.entries
            .iter()
            .filter(|e| e.topic == topic.name)
            .map(|e| {
                serde_json::from_slice(&e.json)
                    .map(|m| (e.header, m))
                    .map_err(|err| ReadError::Decode {
                        path: self.path.clone(),
                        topic: e.topic.clone(),
                        sequence: e.header.sequence as u32,
                        schema: M::SCHEMA_NAME.into(),
                        detail: err.to_string(),
                    })
            })
            .collect()
    }

    /// The messages of `topic` without their headers, in recorded order.
    pub fn payloads<M: Message>(&self, topic: Topic<M>) -> Result<Vec<M>, ReadError> {
        Ok(self.messages(topic)?.into_iter().map(|(_, m)| m).collect())
    }
}

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
const OP_HEADER: u8 = 0x01;
const OP_FOOTER: u8 = 0x02;
const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_CHUNK: u8 = 0x06;
const OP_ATTACHMENT: u8 = 0x09;
const OP_METADATA: u8 = 0x0C;
const OP_DATA_END: u8 = 0x0F;

/// Walks the top-level records and checks every length against the file,
/// and every chunk against its CRC, before the mcap crate trusts them: mcap
/// 0.26 allocates whatever a corrupt length inside a chunk says (an abort,
/// not an error, when it is exabytes), and does not check chunk CRCs while
/// streaming messages.
fn check_record_lengths(bytes: &[u8]) -> Result<(), String> {
    if bytes.len() < 2 * MAGIC.len() || &bytes[..8] != MAGIC {
        return Err("no MCAP magic at the start (is this an MCAP file?)".into());
    }
    let end = bytes.len() - MAGIC.len();
    let mut at = MAGIC.len();
    let u64_at = |i: usize| -> Option<u64> {
        Some(u64::from_le_bytes(bytes.get(i..i + 8)?.try_into().ok()?))
    };
    while at < end {
        let op = bytes[at];
        let len = u64_at(at + 1).ok_or_else(|| format!("record at byte {at} is cut off"))?;
        let body = at + 9;
        if len > (end - body.min(end)) as u64 {
            return Err(format!(
                "record at byte {at} (opcode {op:#04x}) claims {len} bytes but the file has {} left (truncated or corrupt: if its writer was killed, `coupler recover FILE` rewrites what survives)",
                end.saturating_sub(body)
            ));
        }
        if op == OP_CHUNK {
            check_chunk(&bytes[body..body + len as usize])
                .map_err(|e| format!("chunk at byte {at}: {e}"))?;
        }
        at = body + len as usize;
        if op == OP_FOOTER {
            break;
        }
    }
    Ok(())
}

/// Whether `body` is a whole metadata record: a name, then a map whose
/// byte length fills the record exactly (a strong test for a random spot).
fn is_metadata(body: &[u8]) -> bool {
    let u32_at = |i: usize| {
        body.get(i..i + 4)
            .map(|b| u32::from_le_bytes(b.try_into().unwrap()) as usize)
    };
    let Some(name) = u32_at(0) else { return false };
    let Some(map) = 4usize.checked_add(name).and_then(u32_at) else {
        return false;
    };
    8usize.checked_add(name).and_then(|n| n.checked_add(map)) == Some(body.len())
        && std::str::from_utf8(&body[4..4 + name]).is_ok()
}

/// Whether `body` is a whole attachment record whose CRC holds.
fn is_attachment(body: &[u8]) -> bool {
    let u32_at = |i: usize| {
        body.get(i..i + 4)
            .map(|b| u32::from_le_bytes(b.try_into().unwrap()) as usize)
    };
    let u64_at = |i: usize| {
        body.get(i..i + 8)
            .map(|b| u64::from_le_bytes(b.try_into().unwrap()))
    };
    // log_time, create_time, name, media_type, data (u64 length), crc
    let Some(name) = u32_at(16) else { return false };
    let Some(mt_at) = 20usize.checked_add(name) else {
        return false;
    };
    let Some(mt) = u32_at(mt_at) else {
        return false;
    };
    let Some(data_at) = (mt_at + 4).checked_add(mt) else {
        return false;
    };
    let Some(data_len) = u64_at(data_at).and_then(|l| usize::try_from(l).ok()) else {
        return false;
    };
    let Some(crc_at) = (data_at + 8).checked_add(data_len) else {
        return false;
    };
    if crc_at.checked_add(4) != Some(body.len()) {
        return false;
    }
    let crc = u32::from_le_bytes(body[crc_at..].try_into().unwrap());
    crc == 0 || crc32fast::hash(&body[..crc_at]) == crc
}

/// The records of a damaged or unfinished recording that can be trusted,
/// laid out as a readable MCAP data section: the header, the schemas and
/// channels of the summary section (when it survived, so that chunks whose
/// channel was defined in a lost chunk still read), then every whole
/// record in file order. After damage the scan resynchronises on the next
/// chunk whose CRC holds, attachment whose CRC holds, or whole metadata
/// record. Returns the bytes and how many of the input were skipped.
pub fn salvage(bytes: &[u8]) -> Result<(Vec<u8>, usize), String> {
    if bytes.len() < MAGIC.len() || &bytes[..8] != MAGIC {
        return Err("no MCAP magic at the start (is this an MCAP file?)".into());
    }
    let len_at = |at: usize| -> Option<usize> {
        let l = u64::from_le_bytes(bytes.get(at + 1..at + 9)?.try_into().ok()?);
        let l = usize::try_from(l).ok()?;
        (at + 9)
            .checked_add(l)
            .filter(|&end| end <= bytes.len())
            .map(|_| l)
    };
    // a record that can be trusted starts at `at`: its length (body)
    let trusted = |at: usize, strict: bool| -> Option<usize> {
        let len = len_at(at)?;
        let body = &bytes[at + 9..at + 9 + len];
        match bytes[at] {
            OP_CHUNK => check_chunk(body).is_ok().then_some(len),
            OP_ATTACHMENT => is_attachment(body).then_some(len),
            OP_METADATA => is_metadata(body).then_some(len),
            _ if strict => None,
            _ => Some(len),
        }
    };
    let mut out = MAGIC.to_vec();
    let mut data: Vec<u8> = Vec::new();
    let mut skipped = 0usize;
    let mut at = MAGIC.len();
    let mut first = true;
    while at < bytes.len() {
        // after damage only self-checking records resynchronise the scan
        match trusted(at, false) {
            Some(len) if bytes[at] == OP_DATA_END || bytes[at] == OP_FOOTER => {
                let _ = len;
                break;
            }
            Some(len) => {
                let op = bytes[at];
                if op == OP_HEADER && first {
                    out.extend_from_slice(&bytes[at..at + 9 + len]);
                } else if matches!(
                    op,
                    OP_SCHEMA | OP_CHANNEL | OP_CHUNK | OP_ATTACHMENT | OP_METADATA
                ) {
                    data.extend_from_slice(&bytes[at..at + 9 + len]);
                }
                first = false;
                at += 9 + len;
            }
            None => {
                let from = at;
                at += 1;
                while at < bytes.len() && trusted(at, true).is_none() {
                    at += 1;
                }
                skipped += at - from;
            }
        }
    }
    // schemas and channels of the summary section, if its footer survived
    if bytes.len() >= MAGIC.len() + 29 {
        let footer = bytes.len() - MAGIC.len() - 29;
        if bytes[footer] == OP_FOOTER && &bytes[bytes.len() - 8..] == MAGIC {
            let start = u64::from_le_bytes(bytes[footer + 9..footer + 17].try_into().unwrap());
            if let Ok(mut s) = usize::try_from(start)
                && s > MAGIC.len()
                && s < footer
            {
                while s < footer {
                    let Some(len) = len_at(s) else { break };
                    if matches!(bytes[s], OP_SCHEMA | OP_CHANNEL) {
                        out.extend_from_slice(&bytes[s..s + 9 + len]);
                    }
                    s += 9 + len;
                }
            }
        }
    }
    out.extend_from_slice(&data);
    Ok((out, skipped))
}

/// Whether `path` holds nothing its writer got to write: shorter than the
/// MCAP magic, or not starting with it while all zero or empty. A writer
/// killed as it opened a segment leaves such a file (its header was still
/// in the write buffer).
pub fn never_written(path: &Path) -> bool {
    use std::io::Read;
    let Ok(mut f) = std::fs::File::open(path) else {
        return false;
    };
    let mut head = Vec::new();
    if f.by_ref()
        .take(MAGIC.len() as u64)
        .read_to_end(&mut head)
        .is_err()
    {
        return false;
    }
    head.len() < MAGIC.len() && MAGIC.starts_with(&head) || head.iter().all(|&b| b == 0)
}

/// What [`recover`] kept.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recovered {
    pub messages: usize,
    pub metadata: usize,
    pub attachments: usize,
    /// Bytes of the damaged file that could not be used.
    pub lost_bytes: usize,
}

/// Rewrites what survives of an unfinished or damaged recording `input` as
/// a finished MCAP at `output`: every message of every whole chunk, and the
/// metadata and attachments written before the damage.
pub fn recover(input: &Path, output: &Path) -> Result<Recovered, ReadError> {
    let io = |p: &Path, e: &dyn std::fmt::Display| ReadError::Io {
        path: p.to_owned(),
        detail: e.to_string(),
    };
    let bytes = crate::read_input_file(input).map_err(|e| io(input, &e))?;
    let format = |e: &dyn std::fmt::Display| ReadError::Format {
        path: input.to_owned(),
        detail: e.to_string(),
    };
    let io = |p: &Path, e: &dyn std::error::Error| ReadError::Write {
        path: p.to_owned(),
        detail: format!("{}{}", crate::error_chain(e), crate::disk_space_note(p)),
    };
    let (salvaged, skipped) = salvage(&bytes).map_err(|e| format(&e))?;
    let good = &salvaged[..];
    let file = std::fs::File::create(output).map_err(|e| io(output, &e))?;
    let mut w = mcap::WriteOptions::new()
        .profile(crate::recording::PROFILE)
        .compression(Some(mcap::Compression::Zstd))
        .create(std::io::BufWriter::new(file))
        .map_err(|e| io(output, &e))?;
    let mut out = Recovered {
        messages: 0,
        metadata: 0,
        attachments: 0,
        lost_bytes: skipped,
    };
    // metadata and attachments are top-level records
    let records = mcap::read::LinearReader::new_with_options(
        good,
        mcap::read::Options::IgnoreEndMagic.into(),
    )
    .map_err(|e| format(&e))?;
    for r in records {
        match r {
            Ok(mcap::records::Record::Metadata(m)) => {
                w.write_metadata(&m).map_err(|e| io(output, &e))?;
                out.metadata += 1;
            }
            Ok(mcap::records::Record::Attachment { header, data, .. }) => {
                let a = mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                };
                w.attach(&a).map_err(|e| io(output, &e))?;
                out.attachments += 1;
            }
            Ok(_) => {}
            Err(_) => break,
        }
    }
    let mut channels = BTreeMap::new();
    let stream =
        mcap::MessageStream::new_with_options(good, mcap::read::Options::IgnoreEndMagic.into())
            .map_err(|e| format(&e))?;
    for m in stream {
        let Ok(m) = m else { break };
        let id = match channels.get(&m.channel.id) {
            Some(&id) => id,
            None => {
                let schema_id = match &m.channel.schema {
                    Some(s) => w
                        .add_schema(&s.name, &s.encoding, &s.data)
                        .map_err(|e| io(output, &e))?,
                    None => 0,
                };
                let id = w
                    .add_channel(
                        schema_id,
                        &m.channel.topic,
                        &m.channel.message_encoding,
                        &m.channel.metadata,
                    )
                    .map_err(|e| io(output, &e))?;
                channels.insert(m.channel.id, id);
                id
            }
        };
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
        };
        w.write_to_known_channel(&header, &m.data)
            .map_err(|e| io(output, &e))?;
        out.messages += 1;
    }
    w.finish().map_err(|e| io(output, &e))?;
    Ok(out)
}

/// The environment variable that raises [`DEFAULT_READ_LIMIT_MB`].
pub const READ_LIMIT_ENV: &str = "FBAGG_READ_LIMIT_MB";
/// The largest uncompressed chunk a reader accepts unless told otherwise
/// (a corrupt length must not make it allocate without bound).
pub const DEFAULT_READ_LIMIT_MB: u64 = 4096;

fn read_limit_bytes() -> u64 {
    std::env::var(READ_LIMIT_ENV)
        .ok()
        .and_then(|v| v.trim().parse::<u64>().ok())
        .unwrap_or(DEFAULT_READ_LIMIT_MB)
        .saturating_mul(1 << 20)
}

fn check_chunk(c: &[u8]) -> Result<(), String> {
    let cut = || "cut off".to_string();
    let u64_at = |i: usize| {
        c.get(i..i + 8)
            .map(|b| u64::from_le_bytes(b.try_into().unwrap()))
    };
    let u32_at = |i: usize| {
        c.get(i..i + 4)
            .map(|b| u32::from_le_bytes(b.try_into().unwrap()))
    };
    let size = u64_at(16).ok_or_else(cut)?;
    let crc = u32_at(24).ok_or_else(cut)?;
    let name_len = u32_at(28).ok_or_else(cut)? as usize;
    // lengths come from the file: add them without overflow
    let span = |start: usize, len: usize| start.checked_add(len).and_then(|end| c.get(start..end));
    let name = span(32, name_len).ok_or_else(cut)?;
    let rec_len = u64_at(32 + name_len).ok_or_else(cut)?;
    let records =
        span(40 + name_len, usize::try_from(rec_len).map_err(|_| cut())?).ok_or_else(cut)?;
    // no ratio limit: the writer's own chunks compress 13 000 : 1 and more
    // (one large, repetitive message); memory is bounded by a size instead
    let limit = read_limit_bytes();
    if size > limit {
        return Err(format!(
            "claims {size} uncompressed bytes, more than the reading limit of {} MB: if the file is sound, raise the limit with {READ_LIMIT_ENV}=<MB>",
            limit >> 20
        ));
    }
    let data = match name {
        b"" => records.to_vec(),
        b"zstd" => zstd::bulk::decompress(records, size as usize)
            .map_err(|e| format!("does not decompress: {e}"))?,
        other => {
            return Err(format!(
                "compression {:?} is not one this project writes",
                String::from_utf8_lossy(other)
            ));
        }
    };
    if data.len() as u64 != size {
        return Err(format!(
            "decompresses to {} bytes, not the {size} it claims",
            data.len()
        ));
    }
    if crc != 0 && crc32fast::hash(&data) != crc {
        return Err("CRC mismatch (corrupt)".into());
    }
    // a chunk written without a CRC can still hold a corrupt record length
    let mut at = 0usize;
    while at < data.len() {
        let len = data
            .get(at + 1..at + 9)
            .map(|b| u64::from_le_bytes(b.try_into().unwrap()))
            .ok_or_else(|| format!("record at byte {at} of the chunk is cut off"))?;
        if len > (data.len() - at - 9) as u64 {
            return Err(format!(
                "record at byte {at} of the chunk claims {len} bytes (corrupt)"
            ));
        }
        at += 9 + len as usize;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::Sent;
    use crate::messages::{Interval, K0Model, KernelUpdate};
    use crate::recording::{McapFile, RecordSink, RecordedMessage};
    use crate::topics::KERNEL;

    /// One large, repetitive message (a window of a run with p = 1 holds
    /// hundreds of thousands of alike merges) compresses far beyond 1000 : 1;
    /// what the writer wrote, the reader reads.
    #[test]
    fn a_chunk_compressing_beyond_a_thousand_to_one_reads_back() {
        use crate::messages::{Merge, StatsWindow};
        use crate::topics::STATS;
        let dir = std::env::temp_dir().join(format!("fbagg-ratio-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.mcap");
        let mut file = McapFile::create(&path).unwrap();
        let w = StatsWindow {
            window: 0,
            t0_s: 0.0,
            t1_s: 1.0,
            counts_t0: vec![],
            merges: vec![
                Merge {
                    t_s: 0.5,
                    i: 1,
                    j: 1
                };
                4_000_000
            ],
            pairs: vec![],
            counts_t1: vec![],
            bed_volume_m3: 1.0,
            mean_bed_height_m: 1.0,
            pressure_drop_pa: 0.0,
            events: 0,
            wall_s: 0.0,
            cpu_s: 0.0,
        };
        let sent = Sent {
            header: WireHeader {
                sequence: 0,
                log_time_ns: 1,
                publish_time_ns: 1,
            },
            postcard: postcard::to_stdvec(&w).unwrap(),
        };
        file.message(RecordedMessage::from_sent(STATS.channel(), &sent).unwrap())
            .unwrap();
        file.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let json_len = serde_json::to_vec(&w).unwrap().len();
        assert!(
            json_len > 1000 * bytes.len(),
            "{json_len} bytes of JSON in a {} byte file: not above 1000 : 1",
            bytes.len()
        );
        let rec = Recording::open(&path).unwrap();
        assert_eq!(rec.messages(STATS).unwrap()[0].1, w);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_written_recording_reads_back_bit_for_bit() {
        let dir = std::env::temp_dir().join(format!("fbagg-reader-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.mcap");
        let mut file = McapFile::create(&path).unwrap();
        let msg = KernelUpdate {
            window: 3,
            t0_s: 0.1,
            t1_s: 0.2 + 1e-17,
            eta_per_s: std::f64::consts::PI * 1e-7,
            eta_ci95: Interval {
                lo: 1.0 / 3.0,
                hi: 2.0f64.sqrt(),
            },
            eta_batch_ci95: Interval {
                lo: 0.1,
                hi: 3.0f64.sqrt(),
            },
            eta_ls_per_s: 5e-324,
            eta_ls_rel_err: 0.1,
            collisions: u64::MAX,
            k0: K0Model::constant(1e-3),
            k0_ci95: Interval { lo: 0.0, hi: 1.0 },
            aggregations: 7,
            bed_volume_m3: 1.5e-5,
            eta_sliding_per_s: 1.0,
            eta_sliding_ci95: Interval { lo: 0.5, hi: 2.0 },
            eta_sliding_ls_per_s: 1.0,
            eta_sliding_ls_rel_err: 0.5,
            k0_window: 2e-3,
            k0_window_ci95: Interval { lo: 0.0, hi: 1.0 },
            k0_feed: crate::messages::K0Feed::Fitted,
            rate_fits: vec![crate::messages::RateFitRecord {
                rate: K0Model::constant(3.0),
                rel_err: 0.25,
            }],
            rate_fit_chosen: 0,
            extrapolated: true,
            k0_size_exponent: 0.0,
            collision_exponent: crate::messages::SHEAR_POWER,
            collision_scale_per_s: 0.0,
            pair_efficiency: Vec::new(),
            surface: vec![crate::messages::PairRate {
                i: 1,
                j: 7,
                collisions: 3,
                measured_m3_per_s: 1e-300,
                measured_ci95: Interval {
                    lo: 0.0,
                    hi: f64::MAX,
                },
                fitted_m3_per_s: 2.5e-9,
            }],
        };
        let sent = Sent {
            header: WireHeader {
                sequence: 0,
                log_time_ns: 200_000_000,
                publish_time_ns: 9,
            },
            postcard: postcard::to_stdvec(&msg).unwrap(),
        };
        file.message(RecordedMessage::from_sent(KERNEL.channel(), &sent).unwrap())
            .unwrap();
        file.metadata("run", [("seed".to_owned(), "1".to_owned())].into())
            .unwrap();
        file.attachment("scene.toml", "application/toml", b"x = 1".to_vec())
            .unwrap();
        file.finish().unwrap();

        let rec = Recording::open(&path).unwrap();
        let got = rec.messages(KERNEL).unwrap();
        assert_eq!(got, vec![(sent.header, msg)]);
        assert_eq!(rec.metadata["run"]["seed"], "1");
        assert_eq!(rec.attachments["scene.toml"], b"x = 1");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_cut_recording_is_recovered_up_to_its_last_whole_chunk() {
        let dir = std::env::temp_dir().join(format!("fbagg-recover-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (full, cut, fixed) = (
            dir.join("full.mcap"),
            dir.join("cut.mcap"),
            dir.join("fixed.mcap"),
        );
        let mut file = McapFile::create(&full).unwrap();
        file.attachment("scene.toml", "application/toml", b"x = 1".to_vec())
            .unwrap();
        // enough messages for several 64 KiB chunks
        let n = 3000u64;
        for k in 0..n {
            let msg = schemas_test_lifecycle(k);
            let sent = Sent {
                header: WireHeader {
                    sequence: k,
                    log_time_ns: k,
                    publish_time_ns: k,
                },
                postcard: postcard::to_stdvec(&msg).unwrap(),
            };
            file.message(
                RecordedMessage::from_sent(crate::topics::MICRO_LIFECYCLE.channel(), &sent)
                    .unwrap(),
            )
            .unwrap();
        }
        file.finish().unwrap();
        let bytes = std::fs::read(&full).unwrap();
        // a writer killed two thirds of the way through
        std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
        assert!(matches!(
            Recording::open(&cut),
            Err(ReadError::Format { .. } | ReadError::Unfinished { .. })
        ));
        let r = recover(&cut, &fixed).unwrap();
        let rec = Recording::open(&fixed).unwrap();
        assert_eq!(rec.entries.len(), r.messages);
        // every chunk that lies wholly before the cut is kept, and nothing
        // of the one the cut goes through: at most one chunk is lost
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        let cut_at = (bytes.len() * 2 / 3) as u64;
        let (mut whole, mut chunks) = (0usize, 0);
        for index in &summary.chunk_indexes {
            if index.chunk_start_offset + index.chunk_length <= cut_at {
                whole += summary.stream_chunk(&bytes, index).unwrap().count();
                chunks += 1;
            }
        }
        assert!(
            chunks >= 3 && chunks < summary.chunk_indexes.len(),
            "{chunks} chunks"
        );
        assert_eq!(r.messages, whole, "{r:?}");
        // gapless from 0: only the tail is lost
        let seq: Vec<u64> = rec.entries.iter().map(|e| e.header.sequence).collect();
        assert_eq!(seq, (0..seq.len() as u64).collect::<Vec<_>>());
        assert_eq!(rec.attachments["scene.toml"], b"x = 1");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// One flipped byte inside chunk 0 (schemas and channels), 1, 5 or the
    /// last of a finished file:
    /// `recover` keeps every other chunk (it resynchronises on the next
    /// chunk whose CRC holds), the metadata and the attachment.
    #[test]
    fn recover_keeps_every_whole_chunk_around_a_damaged_one() {
        let dir = std::env::temp_dir().join(format!("fbagg-resync-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let full = dir.join("full.mcap");
        let mut file = McapFile::create(&full).unwrap();
        file.metadata("run", [("seed".to_owned(), "7".to_owned())].into())
            .unwrap();
        file.attachment("scene.toml", "application/toml", b"x = 1".to_vec())
            .unwrap();
        let n = 3000u64;
        for k in 0..n {
            let sent = Sent {
                header: WireHeader {
                    sequence: k,
                    log_time_ns: k,
                    publish_time_ns: k,
                },
                postcard: postcard::to_stdvec(&schemas_test_lifecycle(k)).unwrap(),
            };
            file.message(
                RecordedMessage::from_sent(crate::topics::MICRO_LIFECYCLE.channel(), &sent)
                    .unwrap(),
            )
            .unwrap();
        }
        file.metadata("summary", [("wall_s".to_owned(), "1".to_owned())].into())
            .unwrap();
        file.finish().unwrap();
        let bytes = std::fs::read(&full).unwrap();
        // the top-level chunks
        let mut chunks = Vec::new();
        let mut at = 8;
        while at + 9 <= bytes.len() {
            let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
            if bytes[at] == OP_CHUNK {
                chunks.push((at, len));
            }
            if bytes[at] == OP_FOOTER {
                break;
            }
            at += 9 + len;
        }
        assert!(chunks.len() >= 8, "{} chunks", chunks.len());
        for victim in [0, 1, 5, chunks.len() - 1] {
            let (at, len) = chunks[victim];
            let mut bad = bytes.clone();
            bad[at + 9 + len - 10] ^= 0x40;
            let (broken, fixed) = (dir.join("broken.mcap"), dir.join("fixed.mcap"));
            std::fs::write(&broken, &bad).unwrap();
            assert!(
                Recording::open(&broken).is_err(),
                "chunk {victim}: damage not seen"
            );
            let r = recover(&broken, &fixed).unwrap();
            let rec = Recording::open(&fixed).unwrap();
            let seq: Vec<u64> = rec.entries.iter().map(|e| e.header.sequence).collect();
            // exactly one contiguous run of sequence numbers is missing
            let missing: Vec<u64> = (0..n).filter(|k| seq.binary_search(k).is_err()).collect();
            // the first chunk too holds messages (a channel is declared
            // with its first one): its loss is one run like any other's,
            // and the declarations come from the summary section
            assert!(!missing.is_empty(), "chunk {victim}: nothing lost?");
            if victim == 0 {
                assert_eq!(missing[0], 0, "chunk 0: lost {missing:?}");
            }
            assert_eq!(
                missing.last().map_or(0, |l| l - missing[0] + 1),
                missing.len() as u64,
                "chunk {victim}: lost {missing:?}"
            );
            assert!(
                missing.len() < 400,
                "chunk {victim}: lost {} messages",
                missing.len()
            );
            // the chunk and its message index (not self-checking, so skipped)
            assert!(
                r.lost_bytes >= 9 + len && r.lost_bytes < 9 + len + 6000,
                "{r:?}"
            );
            assert_eq!(rec.metadata["run"]["seed"], "7", "chunk {victim}");
            assert_eq!(rec.metadata["summary"]["wall_s"], "1", "chunk {victim}");
            assert_eq!(rec.attachments["scene.toml"], b"x = 1", "chunk {victim}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn schemas_test_lifecycle(k: u64) -> crate::messages::Lifecycle {
        crate::messages::Lifecycle {
            process: "micro-dpm".into(),
            event: crate::messages::LifecycleEvent::Heartbeat,
            version: "0".into(),
            sim_time_s: k as f64 * 1e-3,
            wall_time_ns: k,
            reason: format!("heartbeat number {k} with some text to fill the chunk"),
            published: vec![],
            scene: String::new(),
        }
    }

    /// Found by the fuzzer: a chunk whose record length overflowed an add,
    /// and a chunk without CRC holding a corrupt record length.
    #[test]
    fn fuzz_regressions_are_errors_not_panics() {
        let bytes = include_bytes!("../tests/fuzz-regressions/regression-chunk-length-overflow");
        assert!(Recording::from_bytes(Path::new("x.mcap"), bytes).is_err());
        let _ = salvage(bytes);
    }

    #[test]
    fn a_truncated_recording_is_reported_not_panicked_on() {
        let path = Path::new("cut.mcap");
        let err = Recording::from_bytes(path, b"\x89MCAP0\r\n\x01\x00").unwrap_err();
        assert!(err.to_string().starts_with("cut.mcap: "), "{err}");
    }
}
