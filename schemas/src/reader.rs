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
        let bytes = std::fs::read(path).map_err(|e| ReadError::Io {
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
    let name = c.get(32..32 + name_len).ok_or_else(cut)?;
    let rec_len = u64_at(32 + name_len).ok_or_else(cut)? as usize;
    let records = c
        .get(40 + name_len..40 + name_len + rec_len)
        .ok_or_else(cut)?;
    if size > (1u64 << 32) || size > 1000 * (rec_len as u64).max(1) {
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
            eta_ls_per_s: 5e-324,
            eta_ls_rel_err: 0.1,
            collisions: u64::MAX,
            k0: K0Model::constant(1e-3),
            k0_ci95: Interval { lo: 0.0, hi: 1.0 },
            aggregations: 7,
            bed_volume_m3: 1.5e-5,
            eta_sliding_per_s: 1.0,
            eta_sliding_ci95: Interval { lo: 0.5, hi: 2.0 },
            k0_window: 2e-3,
            k0_window_ci95: Interval { lo: 0.0, hi: 1.0 },
            k0_feed: crate::messages::K0Feed::Fitted,
            rate_fits: vec![crate::messages::RateFitRecord {
                rate: K0Model::constant(3.0),
                rel_err: 0.25,
            }],
            rate_fit_chosen: 0,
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
    fn a_truncated_recording_is_reported_not_panicked_on() {
        let path = Path::new("cut.mcap");
        let err = Recording::from_bytes(path, b"\x89MCAP0\r\n\x01\x00").unwrap_err();
        assert!(err.to_string().starts_with("cut.mcap: "), "{err}");
    }
}
