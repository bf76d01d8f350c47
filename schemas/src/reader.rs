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
        "{path}: the recording has no summary (its writer did not finish); recover it with `coupler recover`"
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

    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Self, ReadError> {
        let format = |e: &dyn std::fmt::Display| ReadError::Format {
            path: path.to_owned(),
            detail: e.to_string(),
        };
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
