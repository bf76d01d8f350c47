//! Recording: every message of a run into one MCAP file.
//!
//! Channels carry JSON messages with `jsonschema` schemas generated from the
//! Rust types ([`crate::jsonschema`]), zstd-compressed chunks. `log_time` is
//! simulation time in ns, `publish_time` the wall clock; the MCAP `sequence`
//! is the publisher's channel sequence number, so gaps would show.
//!
//! [`RecordSink`] is the seam: [`FileSink`] writes on its own thread so the
//! caller's loop never waits on the disk; [`MemorySink`] keeps messages for
//! tests.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use thiserror::Error;

use crate::bus::{Sent, WireHeader};
use crate::topics::{CHANNELS, ChannelInfo};

/// The file of a run's recording segment `index` in the run's folder:
/// `run.mcap`, then `run.1.mcap`, `run.2.mcap`, … (one more per resume),
/// as rosbag2 splits a bag. Sequence numbers go on across segments.
pub fn segment_path(dir: &Path, index: usize) -> PathBuf {
    if index == 0 {
        dir.join("run.mcap")
    } else {
        dir.join(format!("run.{index}.mcap"))
    }
}

/// The recording segments in a run's folder, in order (they are numbered
/// without gaps; the first missing number ends the list).
pub fn segments(dir: &Path) -> Vec<PathBuf> {
    (0..)
        .map(|i| segment_path(dir, i))
        .take_while(|p| p.is_file())
        .collect()
}

/// Segment files of `dir` past its first missing one (`run.7.mcap` when
/// `run.5.mcap` is missing): a folder with any is not one whole recording.
pub fn stray_segments(dir: &Path) -> Vec<PathBuf> {
    let whole = segments(dir).len();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut stray: Vec<(usize, PathBuf)> = entries
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name();
            let index = name
                .to_str()?
                .strip_prefix("run.")?
                .strip_suffix(".mcap")?
                .parse::<usize>()
                .ok()?;
            (index > whole).then(|| (index, e.path()))
        })
        .collect();
    stray.sort();
    stray.into_iter().map(|(_, p)| p).collect()
}

/// MCAP profile string of these recordings.
pub const PROFILE: &str = "fbagg";
/// Target uncompressed chunk size: a killed recorder loses at most this much.
pub const CHUNK_SIZE: u64 = 64 * 1024;

#[derive(Debug, Clone, Error)]
pub enum RecordError {
    #[error("{path}: {detail}")]
    Io { path: PathBuf, detail: String },
    #[error("message on {topic} (sequence {sequence}) could not be turned into JSON: {detail}")]
    Encode {
        topic: String,
        sequence: u64,
        detail: String,
    },
    #[error("the recorder thread is gone: {0}")]
    WriterGone(String),
}

/// One message ready for the recording.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedMessage {
    pub topic: &'static str,
    pub header: WireHeader,
    pub json: Vec<u8>,
}

impl RecordedMessage {
    /// Turns what travelled on the bus into its recorded JSON form.
    pub fn from_sent(channel: &'static ChannelInfo, sent: &Sent) -> Result<Self, RecordError> {
        let json =
            (channel.postcard_to_json)(&sent.postcard).map_err(|detail| RecordError::Encode {
                topic: channel.topic.into(),
                sequence: sent.header.sequence,
                detail,
            })?;
        Ok(RecordedMessage {
            topic: channel.topic,
            header: sent.header,
            json,
        })
    }
}

/// Where recorded messages go.
pub trait RecordSink {
    fn message(&mut self, msg: RecordedMessage) -> Result<(), RecordError>;
    fn metadata(
        &mut self,
        name: &str,
        entries: BTreeMap<String, String>,
    ) -> Result<(), RecordError>;
    fn attachment(
        &mut self,
        name: &str,
        media_type: &str,
        data: Vec<u8>,
    ) -> Result<(), RecordError>;
    /// Writes the summary and closes the file; later calls are errors.
    fn finish(&mut self) -> Result<(), RecordError>;
    /// Puts everything given so far into the file (a whole chunk, handed
    /// to the operating system), and returns once it is there: what a
    /// checkpoint needs before it may count the messages as recorded.
    fn flush(&mut self) -> Result<(), RecordError>;
}

/// Synchronous MCAP writer. A channel of [`CHANNELS`] is declared with its
/// first message, in the chunk that holds it: a chunk of declarations
/// alone says it spans t = 0 (MCAP's bounds of a chunk without messages),
/// and readers that take the earliest chunk's start as the file's (the
/// indexed reader of `@mcap/core`, which Foxglove and Lichtblick use)
/// would start a later segment's timeline at 0. A channel without messages
/// is not in the file.
pub struct McapFile {
    path: PathBuf,
    writer: Option<mcap::Writer<BufWriter<File>>>,
    channel_ids: BTreeMap<&'static str, u16>,
}

impl McapFile {
    pub fn create(path: &Path) -> Result<Self, RecordError> {
        let io = |e: &dyn std::fmt::Display| RecordError::Io {
            path: path.to_owned(),
            detail: e.to_string(),
        };
        let file = File::create(path).map_err(|e| io(&e))?;
        let writer = mcap::WriteOptions::new()
            .profile(PROFILE)
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(CHUNK_SIZE))
            .create(BufWriter::new(file))
            .map_err(|e| io(&e))?;
        Ok(McapFile {
            path: path.to_owned(),
            writer: Some(writer),
            channel_ids: BTreeMap::new(),
        })
    }

    /// The id of `topic`'s channel, declared (with its schema) on first use.
    fn channel_id(&mut self, topic: &'static str) -> Result<u16, RecordError> {
        if let Some(&id) = self.channel_ids.get(topic) {
            return Ok(id);
        }
        let Some(c) = CHANNELS.iter().find(|c| c.topic == topic) else {
            return Err(self.io(format!("{topic}: not a channel of the recording")));
        };
        let schema = serde_json::to_vec(&(c.json_schema)()).map_err(|e| self.io(e))?;
        let mut meta = BTreeMap::new();
        meta.insert("publisher".to_owned(), c.publisher.name().to_owned());
        let w = self.writer()?;
        let declared = w
            .add_schema(c.schema_name, "jsonschema", &schema)
            .and_then(|schema_id| w.add_channel(schema_id, c.topic, "json", &meta));
        let id = declared.map_err(|e| self.io_chain(&e))?;
        self.channel_ids.insert(topic, id);
        Ok(id)
    }

    fn io(&self, e: impl std::fmt::Display) -> RecordError {
        RecordError::Io {
            path: self.path.clone(),
            detail: format!("writing failed: {e}{}", crate::disk_space_note(&self.path)),
        }
    }

    /// [`McapFile::io`] for an error with causes: mcap's I/O error hides
    /// the one that matters ("No space left on device") in its source.
    fn io_chain(&self, e: &dyn std::error::Error) -> RecordError {
        self.io(crate::error_chain(e))
    }

    fn writer(&mut self) -> Result<&mut mcap::Writer<BufWriter<File>>, RecordError> {
        let path = self.path.clone();
        self.writer.as_mut().ok_or(RecordError::Io {
            path,
            detail: "recording already finished".into(),
        })
    }
}

impl RecordSink for McapFile {
    fn message(&mut self, msg: RecordedMessage) -> Result<(), RecordError> {
        let channel_id = self.channel_id(msg.topic)?;
        let sequence = u32::try_from(msg.header.sequence).map_err(|e| self.io(e))?;
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence,
            log_time: msg.header.log_time_ns,
            publish_time: msg.header.publish_time_ns,
        };
        let r = self.writer()?.write_to_known_channel(&header, &msg.json);
        r.map_err(|e| self.io_chain(&e))
    }

    fn metadata(
        &mut self,
        name: &str,
        entries: BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        let m = mcap::records::Metadata {
            name: name.to_owned(),
            metadata: entries,
        };
        let r = self.writer()?.write_metadata(&m);
        r.map_err(|e| self.io_chain(&e))
    }

    fn attachment(
        &mut self,
        name: &str,
        media_type: &str,
        data: Vec<u8>,
    ) -> Result<(), RecordError> {
        let now = crate::wall_clock_ns();
        let a = mcap::Attachment {
            log_time: 0,
            create_time: now,
            name: name.to_owned(),
            media_type: media_type.to_owned(),
            data: data.into(),
        };
        let r = self.writer()?.attach(&a);
        r.map_err(|e| self.io_chain(&e))
    }

    fn flush(&mut self) -> Result<(), RecordError> {
        let r = self.writer()?.flush();
        r.map_err(|e| self.io_chain(&e))
    }

    fn finish(&mut self) -> Result<(), RecordError> {
        let mut w = self
            .writer
            .take()
            .ok_or_else(|| self.io("recording already finished"))?;
        w.finish().map_err(|e| self.io_chain(&e))?;
        let mut inner = w.into_inner();
        std::io::Write::flush(&mut inner).map_err(|e| self.io_chain(&e))?;
        inner.get_ref().sync_all().map_err(|e| self.io_chain(&e))
    }
}

enum Command {
    Message(RecordedMessage),
    Metadata(String, BTreeMap<String, String>),
    Attachment(String, String, Vec<u8>),
    Finish(mpsc::Sender<Result<(), RecordError>>),
    Flush(mpsc::Sender<Result<(), RecordError>>),
}

/// An MCAP file written on a writer thread.
pub struct FileSink {
    tx: Option<mpsc::Sender<Command>>,
    thread: Option<JoinHandle<Result<(), RecordError>>>,
    /// The writer's first error, as soon as it happens: the next call
    /// returns it, so a run stops at a full disk instead of going on
    /// unrecorded.
    failed: std::sync::Arc<std::sync::Mutex<Option<RecordError>>>,
}

impl FileSink {
    pub fn create(path: &Path) -> Result<Self, RecordError> {
        let mut file = McapFile::create(path)?;
        let (tx, rx) = mpsc::channel::<Command>();
        let failed = std::sync::Arc::new(std::sync::Mutex::new(None));
        let seen = failed.clone();
        let thread = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || {
                // The first error stops writing; it is told at once (the
                // next call returns it) and again on finish.
                let mut result = Ok(());
                let note = |r: &Result<(), RecordError>| {
                    if let Err(e) = r
                        && let Ok(mut f) = seen.lock()
                    {
                        f.get_or_insert_with(|| e.clone());
                    }
                };
                for cmd in rx {
                    match cmd {
                        Command::Finish(reply) => {
                            let r = result.and_then(|()| file.finish());
                            let _ = reply.send(r);
                            return Ok(());
                        }
                        Command::Flush(reply) => {
                            let r = result
                                .as_ref()
                                .map_err(Clone::clone)
                                .and_then(|()| file.flush());
                            let _ = reply.send(r);
                        }
                        _ if result.is_err() => {}
                        Command::Message(m) => result = file.message(m),
                        Command::Metadata(n, e) => result = file.metadata(&n, e),
                        Command::Attachment(n, t, d) => result = file.attachment(&n, &t, d),
                    }
                    note(&result);
                }
                // Sender dropped without finish (a panic upstream): still close the file.
                result.and_then(|()| file.finish())
            })
            .map_err(|e| RecordError::WriterGone(e.to_string()))?;
        Ok(FileSink {
            tx: Some(tx),
            thread: Some(thread),
            failed,
        })
    }

    fn send(&self, cmd: Command) -> Result<(), RecordError> {
        // a write after the writer failed is refused with its error (flush
        // and finish go through: they report it themselves)
        if !matches!(cmd, Command::Finish(_) | Command::Flush(_))
            && let Some(e) = self.failed.lock().ok().and_then(|f| f.clone())
        {
            return Err(e);
        }
        self.tx
            .as_ref()
            .ok_or_else(|| RecordError::WriterGone("finished".into()))?
            .send(cmd)
            .map_err(|e| RecordError::WriterGone(e.to_string()))
    }
}

impl RecordSink for FileSink {
    fn message(&mut self, msg: RecordedMessage) -> Result<(), RecordError> {
        self.send(Command::Message(msg))
    }
    fn metadata(
        &mut self,
        name: &str,
        entries: BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        self.send(Command::Metadata(name.into(), entries))
    }
    fn attachment(
        &mut self,
        name: &str,
        media_type: &str,
        data: Vec<u8>,
    ) -> Result<(), RecordError> {
        self.send(Command::Attachment(name.into(), media_type.into(), data))
    }
    fn flush(&mut self) -> Result<(), RecordError> {
        let (reply_tx, reply_rx) = mpsc::channel();
        self.send(Command::Flush(reply_tx))?;
        reply_rx
            .recv()
            .map_err(|e| RecordError::WriterGone(e.to_string()))?
    }
    fn finish(&mut self) -> Result<(), RecordError> {
        let (reply_tx, reply_rx) = mpsc::channel();
        self.send(Command::Finish(reply_tx))?;
        self.tx = None;
        let r = reply_rx
            .recv()
            .map_err(|e| RecordError::WriterGone(e.to_string()))?;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        r
    }
}

impl Drop for FileSink {
    fn drop(&mut self) {
        if self.tx.is_some() {
            let _ = self.finish();
        }
    }
}

/// Everything recorded, kept in memory (tests).
#[derive(Debug, Default, Clone)]
pub struct MemoryRecording {
    pub messages: Vec<RecordedMessage>,
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
    pub attachments: Vec<(String, String, Vec<u8>)>,
    pub finished: bool,
}

/// A sink whose recording can be inspected while it is written.
#[derive(Debug, Default, Clone)]
pub struct MemorySink(pub Arc<Mutex<MemoryRecording>>);

impl RecordSink for MemorySink {
    fn message(&mut self, msg: RecordedMessage) -> Result<(), RecordError> {
        self.0.lock().unwrap().messages.push(msg);
        Ok(())
    }
    fn metadata(
        &mut self,
        name: &str,
        entries: BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        self.0.lock().unwrap().metadata.push((name.into(), entries));
        Ok(())
    }
    fn attachment(
        &mut self,
        name: &str,
        media_type: &str,
        data: Vec<u8>,
    ) -> Result<(), RecordError> {
        let mut r = self.0.lock().unwrap();
        r.attachments.push((name.into(), media_type.into(), data));
        Ok(())
    }
    fn finish(&mut self) -> Result<(), RecordError> {
        self.0.lock().unwrap().finished = true;
        Ok(())
    }
    fn flush(&mut self) -> Result<(), RecordError> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::topics::STATS;

    /// The memory sink keeps what a file sink would write, in order.
    #[test]
    fn the_memory_sink_keeps_everything_in_order() {
        let sink = MemorySink::default();
        let mut s: Box<dyn RecordSink> = Box::new(sink.clone());
        for k in 0..3u64 {
            let m = RecordedMessage {
                topic: STATS.name,
                header: WireHeader {
                    sequence: k,
                    log_time_ns: k,
                    publish_time_ns: 0,
                },
                json: format!("{{\"k\":{k}}}").into_bytes(),
            };
            s.message(m).unwrap();
        }
        s.metadata("run", BTreeMap::new()).unwrap();
        s.finish().unwrap();
        let r = sink.0.lock().unwrap();
        assert!(r.finished);
        assert_eq!(
            r.messages
                .iter()
                .map(|m| m.header.sequence)
                .collect::<Vec<_>>(),
            vec![0, 1, 2]
        );
        assert_eq!(r.metadata.len(), 1);
    }
}
