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
    #[error("{path}: not a readable MCAP recording: {detail}")]
    Format { path: PathBuf, detail: String },
    #[error(
        "{path}: not a finished MCAP recording: it has no summary section (its writer did not finish: killed or out of disk?)"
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
    pub fn open(path: &Path) -> Result<Self, ReadError> {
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
const OP_FOOTER: u8 = 0x02;
const OP_CHUNK: u8 = 0x06;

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
                "record at byte {at} (opcode {op:#04x}) claims {len} bytes but the file has {} left (truncated or corrupt)",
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

/// The length of the longest prefix of `bytes` made of whole, valid
/// top-level records (magic, then records whose lengths fit and whose
/// chunks pass their CRC): what survives of a recording whose writer died.
pub fn complete_prefix(bytes: &[u8]) -> Result<usize, String> {
    if bytes.len() < MAGIC.len() || &bytes[..8] != MAGIC {
        return Err("no MCAP magic at the start (is this an MCAP file?)".into());
    }
    let mut at = MAGIC.len();
    loop {
        let Some(len) = bytes
            .get(at + 1..at + 9)
            .map(|b| u64::from_le_bytes(b.try_into().unwrap()))
        else {
            return Ok(at);
        };
        let body = at + 9;
        if len > (bytes.len() - body.min(bytes.len())) as u64 {
            return Ok(at);
        }
        if bytes[at] == OP_CHUNK && check_chunk(&bytes[body..body + len as usize]).is_err() {
            return Ok(at);
        }
        at = body + len as usize;
    }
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
    let cut = complete_prefix(&bytes).map_err(|e| format(&e))?;
    let good = &bytes[..cut];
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
        lost_bytes: bytes.len() - cut,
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
    if size > (1u64 << 32) || size > rec_len.max(1).saturating_mul(1000) {
        return Err(format!(
            "claims {size} uncompressed bytes from {rec_len} (corrupt)"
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
        assert!(r.messages > 1000 && (r.messages as u64) < n, "{r:?}");
        // gapless from 0: only the tail is lost
        let seq: Vec<u64> = rec.entries.iter().map(|e| e.header.sequence).collect();
        assert_eq!(seq, (0..seq.len() as u64).collect::<Vec<_>>());
        assert_eq!(rec.attachments["scene.toml"], b"x = 1");
        std::fs::remove_dir_all(&dir).unwrap();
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
        }
    }

    /// Found by the fuzzer: a chunk whose record length overflowed an add,
    /// and a chunk without CRC holding a corrupt record length.
    #[test]
    fn fuzz_regressions_are_errors_not_panics() {
        let bytes = include_bytes!("../tests/fuzz-regressions/regression-chunk-length-overflow");
        assert!(Recording::from_bytes(Path::new("x.mcap"), bytes).is_err());
        let _ = complete_prefix(bytes);
    }

    #[test]
    fn a_truncated_recording_is_reported_not_panicked_on() {
        let path = Path::new("cut.mcap");
        let err = Recording::from_bytes(path, b"\x89MCAP0\r\n\x01\x00").unwrap_err();
        assert!(err.to_string().starts_with("cut.mcap: "), "{err}");
    }
}
