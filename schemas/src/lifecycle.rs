//! Lifecycle messages: how each process says it started, finished or failed.

use std::time::{Duration, Instant};

use crate::bus::{Bus, BusError, Publisher, Sent, Subscriber};
use crate::messages::{Lifecycle, LifecycleEvent, TopicCount};
use crate::topics::{Process, lifecycle_topic};

/// A process's lifecycle channel.
pub struct LifecyclePublisher {
    process: Process,
    version: &'static str,
    publisher: Publisher<Lifecycle>,
    /// See [`Lifecycle::scene`].
    scene: String,
}

impl LifecyclePublisher {
    pub fn new(bus: &Bus, version: &'static str) -> Result<Self, BusError> {
        Ok(LifecyclePublisher {
            process: bus.process(),
            version,
            publisher: bus.publisher(lifecycle_topic(bus.process()))?,
            scene: String::new(),
        })
    }

    /// Names the scene (its text) in the process's `started`.
    pub fn for_scene(mut self, text: &str) -> Self {
        self.scene = scene_id(text);
        self
    }

    pub fn publisher(&self) -> &Publisher<Lifecycle> {
        &self.publisher
    }

    /// See [`Publisher::resume_at`].
    pub fn resume_at(&mut self, published: u64) {
        self.publisher.resume_at(published);
    }

    /// Sends one lifecycle event. `published` lists the process's other
    /// channels with their message counts; this channel is added to it.
    pub fn send(
        &mut self,
        event: LifecycleEvent,
        sim_time_s: f64,
        reason: &str,
        mut published: Vec<TopicCount>,
    ) -> Result<Sent, BusError> {
        published.push(TopicCount {
            topic: self.publisher.topic().to_owned(),
            count: self.publisher.published(),
        });
        let msg = Lifecycle {
            process: self.process.name().to_owned(),
            event,
            version: self.version.to_owned(),
            sim_time_s,
            wall_time_ns: crate::wall_clock_ns(),
            reason: reason.to_owned(),
            published,
            scene: if event == LifecycleEvent::Started {
                self.scene.clone()
            } else {
                String::new()
            },
        };
        self.publisher.send(crate::sim_time_ns(sim_time_s), &msg)
    }

    /// Sends the process's last lifecycle message (as [`Self::send`]) and
    /// waits for the coupler to acknowledge having recorded it and every
    /// message before it ([`await_ack`]); returns whether it did.
    pub fn send_last(
        &mut self,
        event: LifecycleEvent,
        sim_time_s: f64,
        reason: &str,
        published: Vec<TopicCount>,
        coupler_life: &Subscriber<Lifecycle>,
    ) -> Result<bool, BusError> {
        let last = self.send(event, sim_time_s, reason, published)?;
        Ok(await_ack(coupler_life, self.process, &last))
    }
}

/// A scene's identity in [`Lifecycle::scene`]: 16 hex digits of the hash of its text.
/// Set by `coupler live` in the environment of the peers it starts.
pub const CHILD_ENV: &str = "FBAGG_CHILD";

/// Whether this peer was started by hand (three terminals), not by
/// `coupler live`: it then says on stderr what it waits for and what it did.
pub fn started_by_hand() -> bool {
    std::env::var_os(CHILD_ENV).is_none()
}

pub fn scene_id(text: &str) -> String {
    format!("{:016x}", crate::checkpoint::scene_hash(text))
}

/// After a process's `started`: waits until the coupler answers
/// `attached` (its subscribers have connected to this process's channels),
/// so that a burst of messages cannot meet an unconnected subscriber.
/// Gives up with an error when stopped, when the coupler's node is gone,
/// or after [`crate::bus::CONNECT_TIMEOUT`].
pub fn await_attached(
    bus: &Bus,
    coupler_life: &Subscriber<Lifecycle>,
    process: Process,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<(), BusError> {
    let start = Instant::now();
    let mut last = Instant::now();
    loop {
        while let Some(m) = coupler_life.try_recv()? {
            if m.message.event == LifecycleEvent::Attached && m.message.reason == process.name() {
                return Ok(());
            }
        }
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            return Err(BusError::Stopped {
                topic: crate::topics::COUPLER_LIFECYCLE.name.into(),
            });
        }
        if let Some((_, how)) = bus.lost_peer_every(&[Process::Coupler], &mut last) {
            return Err(BusError::Abandoned {
                topic: crate::topics::COUPLER_LIFECYCLE.name.into(),
                why: format!("the coupler is {how} before it answered `started`"),
            });
        }
        if start.elapsed() > crate::bus::CONNECT_TIMEOUT {
            return Err(BusError::NoSubscriber {
                topic: crate::topics::COUPLER_LIFECYCLE.name.into(),
                missing: "the coupler's `attached`".into(),
                timeout_s: crate::bus::CONNECT_TIMEOUT.as_secs(),
            });
        }
        std::thread::sleep(Duration::from_micros(200));
    }
}

/// How long a stopping peer waits for the coupler's acknowledgement (the
/// coupler answers within milliseconds; this is room for a loaded machine).
pub const ACK_TIMEOUT: Duration = Duration::from_secs(3);

/// After a process's last lifecycle message (`last`, as sent): waits until
/// the coupler acknowledges having recorded every message the process
/// published, so that exiting cannot lose any (a publisher's samples go with
/// it if the subscriber never mapped its memory). Returns whether the
/// acknowledgement came before [`ACK_TIMEOUT`]; when it did not, says so
/// on stderr.
pub fn await_ack(coupler_life: &Subscriber<Lifecycle>, process: Process, last: &Sent) -> bool {
    let Ok(mine) = postcard::from_bytes::<Lifecycle>(&last.postcard) else {
        return false;
    };
    // the last message counted those before it; it is recorded too
    let want: Vec<(String, u64)> = mine
        .published
        .iter()
        .map(|c| {
            (
                c.topic.clone(),
                c.count + u64::from(c.topic.ends_with("/lifecycle")),
            )
        })
        .collect();
    let deadline = Instant::now() + ACK_TIMEOUT;
    while Instant::now() < deadline {
        while let Ok(Some(m)) = coupler_life.try_recv() {
            let m = m.message;
            if m.event == LifecycleEvent::Ack && m.reason == process.name() {
                let covered = want.iter().all(|(topic, n)| {
                    m.published
                        .iter()
                        .any(|c| &c.topic == topic && c.count >= *n)
                });
                if covered {
                    return true;
                }
            }
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    // said here, once for every caller: the exit that follows may lose data
    eprintln!(
        "{}: the coupler did not acknowledge this process's last messages within {} s (stopped, frozen or gone?): the recording may lack them",
        process.name(),
        ACK_TIMEOUT.as_secs()
    );
    false
}
