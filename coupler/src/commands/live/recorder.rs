//! The recorder: every message of the run into the MCAP, split into
//! segments when asked, sequence gaps reported.

use super::*;

/// A recording split into segments: where the next one goes and what
/// each begins with.
pub(super) struct Segments {
    pub(super) split: Split,
    pub(super) dir: PathBuf,
    /// The segment being written.
    pub(super) index: usize,
    pub(super) run_meta: BTreeMap<String, String>,
    pub(super) scene_text: String,
    /// Message bytes in the segment, and its first message's sim time.
    pub(super) bytes: u64,
    pub(super) start_ns: Option<u64>,
}

impl Segments {
    /// Whether `json_len` bytes at `log_time_ns` go into a new segment.
    pub(super) fn full(&self, json_len: usize, log_time_ns: u64) -> bool {
        if self.bytes == 0 {
            return false;
        }
        self.split
            .max_bytes
            .is_some_and(|m| self.bytes + json_len as u64 > m)
            || match (self.split.max_duration_ns, self.start_ns) {
                (Some(d), Some(t0)) => log_time_ns >= t0.saturating_add(d),
                _ => false,
            }
    }

    /// Opens the segment `index` and writes its metadata and attachment.
    pub(super) fn open(&mut self, index: usize) -> Result<Box<dyn RecordSink>> {
        self.index = index;
        self.bytes = 0;
        self.start_ns = None;
        let path = schemas::recording::segment_path(&self.dir, index);
        let mut sink: Box<dyn RecordSink> = Box::new(FileSink::create(&path)?);
        let mut meta = self.run_meta.clone();
        meta.insert("segment".into(), index.to_string());
        sink.metadata("run", meta)?;
        sink.attachment(
            "scene.toml",
            "application/toml",
            self.scene_text.clone().into_bytes(),
        )?;
        Ok(sink)
    }
}

/// The recorder and every publication of the coupler go through here, so
/// that what it sends is recorded exactly as sent.
pub(super) struct Recorder {
    pub(super) sink: Box<dyn RecordSink>,
    pub(super) counts: BTreeMap<&'static str, u64>,
    /// Latest sim time recorded, ns: record-only channels are stamped with it.
    pub(super) t_ns: u64,
    /// The sequence number each channel's next message must carry.
    pub(super) next_sequence: BTreeMap<&'static str, u64>,
    /// Sequence gaps seen (messages lost on the way): each a sentence.
    pub(super) gaps: Vec<String>,
    /// How the recording is split, when it is.
    pub(super) segments: Option<Segments>,
}

impl Recorder {
    pub(super) fn new(sink: Box<dyn RecordSink>) -> Self {
        Recorder {
            segments: None,
            sink,
            counts: BTreeMap::new(),
            t_ns: 0,
            next_sequence: BTreeMap::new(),
            gaps: Vec::new(),
        }
    }

    /// Records `msg` on a channel that only the recording has (Foxglove's
    /// native types); its sequence numbers count from 0 like any other.
    pub(super) fn record_local<M: Message>(
        &mut self,
        topic: schemas::topics::Topic<M>,
        log_time_ns: u64,
        msg: &M,
    ) -> Result<()> {
        let channel = topic.channel();
        let sequence = self.counts.get(channel.topic).copied().unwrap_or(0);
        let sent = Sent {
            header: schemas::bus::WireHeader {
                sequence,
                log_time_ns,
                publish_time_ns: schemas::wall_clock_ns(),
            },
            postcard: schemas::bus::encode(msg)
                .map_err(|e| anyhow!("encoding {}: {e}", channel.topic))?,
        };
        self.record(channel, &sent)
    }

    /// A foxglove.Log line from `process` at the latest sim time.
    pub(super) fn log(&mut self, process: &str, level: u8, message: &str) -> Result<()> {
        let log = schemas::foxglove::Log {
            timestamp: schemas::foxglove::Time::from_ns(self.t_ns),
            level,
            message: message.to_owned(),
            name: process.to_owned(),
            file: String::new(),
            line: 0,
        };
        self.record_local(LOG, self.t_ns, &log)
    }

    pub(super) fn record(
        &mut self,
        channel: &'static schemas::topics::ChannelInfo,
        sent: &Sent,
    ) -> Result<()> {
        let msg = RecordedMessage::from_sent(channel, sent)?;
        if let Some(seg) = self.segments.as_mut() {
            if seg.full(msg.json.len(), msg.header.log_time_ns) {
                self.sink.finish()?;
                let next = seg.index + 1;
                self.sink = seg.open(next)?;
            }
            seg.bytes += msg.json.len() as u64;
            seg.start_ns.get_or_insert(msg.header.log_time_ns);
        }
        self.sink.message(msg)?;
        *self.counts.entry(channel.topic).or_default() += 1;
        // a message lost on the bus shows as a jump in the sequence: say so
        // at once, in the recording too, and fail the run at its end
        let next = self.next_sequence.entry(channel.topic).or_insert(0);
        let seq = sent.header.sequence;
        let expected = *next;
        *next = seq + 1;
        if seq != expected {
            let why = if seq > expected {
                format!(
                    "{}: {} message(s) lost on the bus before sequence {seq}",
                    channel.topic,
                    seq - expected
                )
            } else {
                format!(
                    "{}: sequence {seq} arrived after {} (repeated or reordered)",
                    channel.topic,
                    expected - 1
                )
            };
            eprintln!("coupler: {why}");
            self.gaps.push(why.clone());
            self.log("coupler", schemas::foxglove::ERROR, &why)?;
        }
        self.t_ns = self.t_ns.max(sent.header.log_time_ns);
        // every lifecycle event but a heartbeat is a log line too
        if channel.topic.ends_with("/lifecycle")
            && let Ok(l) = decode::<Lifecycle>(channel.topic, &sent.postcard)
            && l.event != LifecycleEvent::Heartbeat
        {
            let level = match l.event {
                LifecycleEvent::Failed | LifecycleEvent::PeerLost => schemas::foxglove::ERROR,
                _ => schemas::foxglove::INFO,
            };
            let text = if l.reason.is_empty() {
                format!("{:?}", l.event)
            } else {
                format!("{:?}: {}", l.event, l.reason)
            };
            self.log(&l.process, level, &text)?;
        }
        Ok(())
    }

    pub(super) fn publish<M: Message>(
        &mut self,
        publisher: &mut Publisher<M>,
        log_time_ns: u64,
        msg: &M,
    ) -> Result<()> {
        let sent = publisher.send(log_time_ns, msg)?;
        let channel = schemas::topics::channel(publisher.topic()).expect("known topic");
        self.record(channel, &sent)
    }
}
