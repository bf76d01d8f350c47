//! The recorder: every message of the run into the MCAP, split into
//! segments when asked, sequence gaps reported.

use super::*;

/// A recording split into segments: where the next one goes and what
/// each begins with.
///
/// Split by size, a message goes into the segment being written and a
/// full one is finished. Split by duration, segments cut on simulated
/// time: a segment spans whole multiples of the duration from its first
/// message's, and a message goes where its `log_time` says, even when it
/// arrives late (a particle snapshot behind the coupler's lifecycle).
/// Earlier segments are therefore kept open until every publisher has
/// gone a duration past their end; a message older than every open
/// segment (never seen) would go into the oldest.
pub(super) struct Segments {
    pub(super) split: Split,
    pub(super) dir: PathBuf,
    /// The segment being written (the newest).
    pub(super) index: usize,
    pub(super) run_meta: BTreeMap<String, String>,
    pub(super) scene_text: String,
    /// Message bytes in the newest segment, and where its span starts
    /// (split by duration: a multiple of it; by size: its first message).
    pub(super) bytes: u64,
    pub(super) start_ns: Option<u64>,
    /// Split by duration: earlier segments still open, oldest first, each
    /// with its span's start.
    pub(super) older: Vec<(u64, Box<dyn RecordSink>)>,
    /// The latest `log_time` each process has published, ns.
    pub(super) latest_ns: BTreeMap<Process, u64>,
}

/// Where a message goes.
pub(super) enum Place {
    Newest,
    /// A new segment, the newest made older (or finished).
    Next,
    /// An earlier segment still open (an index into `older`).
    Older(usize),
}

impl Segments {
    /// Where `json_len` bytes at `log_time_ns` go.
    pub(super) fn place(&self, json_len: usize, log_time_ns: u64) -> Place {
        if self.bytes == 0 {
            return Place::Newest;
        }
        let full = self
            .split
            .max_bytes
            .is_some_and(|m| self.bytes + json_len as u64 > m);
        let (Some(d), Some(start)) = (self.split.max_duration_ns, self.start_ns) else {
            return if full { Place::Next } else { Place::Newest };
        };
        let span = log_time_ns / d * d;
        if span > start || (full && log_time_ns >= start) {
            Place::Next
        } else if log_time_ns >= start || self.older.is_empty() {
            Place::Newest
        } else {
            // the newest open segment it falls in, else the oldest open
            let k = self
                .older
                .iter()
                .rposition(|(s, _)| *s <= log_time_ns)
                .unwrap_or(0);
            Place::Older(k)
        }
    }

    /// The span start of a new segment whose first message is at
    /// `log_time_ns`.
    fn span_start(&self, log_time_ns: u64) -> u64 {
        match self.split.max_duration_ns {
            Some(d) => log_time_ns / d * d,
            None => log_time_ns,
        }
    }

    /// Finishes the older segments that nothing more can reach: every
    /// process a duration past their end.
    fn finish_settled(&mut self) -> Result<()> {
        let (Some(d), Some(newest)) = (self.split.max_duration_ns, self.start_ns) else {
            return Ok(());
        };
        let watermark = Process::ALL
            .iter()
            .map(|p| self.latest_ns.get(p).copied().unwrap_or(0))
            .min()
            .unwrap_or(0);
        while !self.older.is_empty() {
            let end = self.older.get(1).map_or(newest, |(s, _)| *s);
            if end.saturating_add(d) > watermark {
                break;
            }
            let (_, mut sink) = self.older.remove(0);
            sink.finish()?;
        }
        Ok(())
    }

    /// Every open segment, oldest first (the newest given by the caller).
    fn finish_older(&mut self) -> Result<()> {
        let mut first_error = Ok(());
        for (_, mut sink) in self.older.drain(..) {
            let r = sink.finish();
            if first_error.is_ok() {
                first_error = r;
            }
        }
        Ok(first_error?)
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
        let t_ns = msg.header.log_time_ns;
        let mut older = None;
        if let Some(seg) = self.segments.as_mut() {
            match seg.place(msg.json.len(), t_ns) {
                Place::Newest => {}
                Place::Next => {
                    let start = seg.start_ns.unwrap_or(0);
                    let next = seg.index + 1;
                    let done = std::mem::replace(&mut self.sink, seg.open(next)?);
                    if seg.split.max_duration_ns.is_some() {
                        seg.older.push((start, done));
                    } else {
                        let mut done = done;
                        done.finish()?;
                    }
                }
                Place::Older(k) => older = Some(k),
            }
            if older.is_none() {
                seg.bytes += msg.json.len() as u64;
                if seg.start_ns.is_none() {
                    seg.start_ns = Some(seg.span_start(t_ns));
                }
            }
            let latest = seg.latest_ns.entry(channel.publisher).or_insert(0);
            *latest = (*latest).max(t_ns);
        }
        match (older, self.segments.as_mut()) {
            (Some(k), Some(seg)) => seg.older[k].1.message(msg)?,
            _ => self.sink.message(msg)?,
        }
        if let Some(seg) = self.segments.as_mut() {
            seg.finish_settled()?;
        }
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

    /// Puts everything recorded so far into the files (every open
    /// segment): what a checkpoint needs.
    pub(super) fn flush(&mut self) -> Result<()> {
        if let Some(seg) = self.segments.as_mut() {
            for (_, sink) in &mut seg.older {
                sink.flush()?;
            }
        }
        Ok(self.sink.flush()?)
    }

    /// Finishes every open segment, the newest with the run's `summary`.
    pub(super) fn finish(&mut self, summary: BTreeMap<String, String>) -> Result<()> {
        let older = match self.segments.as_mut() {
            Some(seg) => seg.finish_older(),
            None => Ok(()),
        };
        let newest = self
            .sink
            .metadata("summary", summary)
            .and_then(|()| self.sink.finish());
        older.and(Ok(newest?))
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
