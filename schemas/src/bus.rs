//! The iceoryx2 plumbing every process shares.
//!
//! Wire format (a choice, written down): each service carries a `[u8]` slice
//! holding the postcard encoding of one message, behind a `#[repr(C)]`
//! [`WireHeader`] user header with the channel sequence number and the two
//! timestamps that go into MCAP. A byte slice keeps the messages' variable,
//! sparse class data (hundreds of classes after aggregation) with no fixed cap
//! and lets every message type share one service definition; postcard encodes
//! f64 bit for bit, so replay sees exactly what the live run saw.
//!
//! Settings (the same in every process, because [`Bus::service`] is the only
//! place a service is opened):
//! * lossless: no safe overflow, publishers retry until delivered;
//! * a backpressure handler gives up on a subscriber that has not taken a
//!   sample for [`BACKPRESSURE_TIMEOUT`] (a dead or stuck peer), so a publisher
//!   never hangs forever; the send then fails and the caller reports it;
//! * iceoryx2's own signal handling is disabled; processes use `ctrlc`;
//! * service names are prefixed by the run id, so two runs never meet.

use std::marker::PhantomData;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::node::NodeView;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use thiserror::Error;

use crate::topics::{ChannelInfo, Message, Process, Topic};

/// iceoryx2 service flavour: inter-process.
pub type Ipc = ipc::Service;

/// Samples a subscriber may hold unread before the publisher waits.
pub const SUBSCRIBER_BUFFER: usize = 256;
/// A subscriber that takes nothing for this long is given up on.
pub const BACKPRESSURE_TIMEOUT: Duration = Duration::from_secs(5);
/// How often processes look for dead peers.
pub const PEER_CHECK: Duration = Duration::from_millis(100);
/// How long a publisher waits for its subscribers to connect.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(30);

/// Header in front of every message on the bus.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("fbagg::WireHeader")]
pub struct WireHeader {
    /// Per-channel sequence number, from 0, gapless.
    pub sequence: u64,
    /// Simulation time of the message, ns (MCAP `log_time`).
    pub log_time_ns: u64,
    /// Wall clock at publication, ns since the Unix epoch (MCAP `publish_time`).
    pub publish_time_ns: u64,
}

#[derive(Debug, Error)]
pub enum BusError {
    #[error("iceoryx2 {what} failed: {detail}")]
    Iceoryx { what: String, detail: String },
    #[error("message on {topic} could not be encoded or decoded: {detail}")]
    Codec { topic: String, detail: String },
    #[error(
        "{topic}: no {missing} subscribed within {timeout_s} s (is it running with the same --run-id?)"
    )]
    NoSubscriber {
        topic: String,
        missing: String,
        timeout_s: u64,
    },
    #[error("{topic}: a subscriber took nothing for {timeout_s} s; the message was not delivered")]
    Undelivered { topic: String, timeout_s: u64 },
    #[error("stopped while waiting on {topic}")]
    Stopped { topic: String },
    #[error("{topic}: gave up waiting for subscribers: {why}")]
    Abandoned { topic: String, why: String },
    #[error(
        "--run-id {0:?}: a run id is 1-64 characters of [A-Za-z0-9_-], starting with a letter or digit"
    )]
    BadRunId(String),
    #[error(
        "run id {run_id} is in use: a {process} of that run is running (pid {pid}); choose another --run-id"
    )]
    RunIdInUse {
        run_id: String,
        process: String,
        pid: String,
    },
    #[error("claiming run id {run_id}: {path}: {source}")]
    Claim {
        run_id: String,
        path: String,
        source: std::io::Error,
    },
}

/// A process's hold on its run id: an exclusive `flock` on
/// `/tmp/fbagg-runs/<run id>.<process>.lock` for as long as it lives, so
/// that a second process of the same name and run id fails at once
/// instead of talking to the first one's peers. The lock goes with the
/// process, however it ends. The folder is [`CLAIMS_DIR`], fixed, not
/// `$TMPDIR`: iceoryx2's service names are the machine's (its state lives
/// under the fixed `/tmp/iceoryx2/`), so two runs with one id collide
/// whatever their `TMPDIR`s, and the lock must see both.
#[derive(Debug)]
pub struct RunClaim {
    _file: std::fs::File,
}

/// Where the run-id locks are: one folder for the whole machine, as the
/// bus's service names are (see [`RunClaim`]).
pub const CLAIMS_DIR: &str = "/tmp/fbagg-runs";

/// Claims `run_id` for `process` (see [`RunClaim`]).
pub fn claim_run_id(process: Process, run_id: &str) -> Result<RunClaim, BusError> {
    validate_run_id(run_id)?;
    let dir = std::path::Path::new(CLAIMS_DIR);
    let path = dir.join(format!("{run_id}.{}.lock", process.name()));
    let claim_err = |source| BusError::Claim {
        run_id: run_id.to_owned(),
        path: path.display().to_string(),
        source,
    };
    std::fs::create_dir_all(dir).map_err(claim_err)?;
    match crate::lock_exclusive(&path) {
        Ok(file) => Ok(RunClaim { _file: file }),
        Err(crate::LockError::Held(pid)) => Err(BusError::RunIdInUse {
            run_id: run_id.to_owned(),
            process: process.name().to_owned(),
            pid,
        }),
        Err(crate::LockError::Io(e)) => Err(claim_err(e)),
    }
}

fn ice(what: impl Into<String>, e: impl std::fmt::Debug) -> BusError {
    BusError::Iceoryx {
        what: what.into(),
        detail: format!("{e:?}"),
    }
}

/// One process's connection to the bus of one run.
pub struct Bus {
    _claim: RunClaim,
    node: Node<Ipc>,
    run_id: String,
    process: Process,
    stop: Arc<AtomicBool>,
    /// A peer seen absent once (see [`Bus::lost_peer_every`]).
    suspect: std::cell::Cell<Option<Process>>,
}

type Service =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, [u8], WireHeader>;

impl Bus {
    /// Joins the bus of `run_id` as `process`. `stop` is the process's Ctrl-C
    /// flag: waits on the bus give up when it is set.
    pub fn new(process: Process, run_id: &str, stop: Arc<AtomicBool>) -> Result<Self, BusError> {
        let claim = claim_run_id(process, run_id)?;
        // iceoryx2 warns that it runs on its default config; keep its log for errors
        set_log_level_from_env_or(LogLevel::Error);
        let name = format!("{}-{}", process.name(), run_id);
        let node_name = NodeName::new(&name).map_err(|e| ice("node name", e))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| ice("node creation", e))?;
        Ok(Bus {
            _claim: claim,
            node,
            run_id: run_id.to_owned(),
            process,
            stop,
            suspect: std::cell::Cell::new(None),
        })
    }

    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    pub fn process(&self) -> Process {
        self.process
    }

    pub fn stop_flag(&self) -> &Arc<AtomicBool> {
        &self.stop
    }

    /// The one place a service is opened: same settings in every process.
    fn service(&self, topic: &str) -> Result<Service, BusError> {
        let name = format!("fbagg/{}{}", self.run_id, topic);
        let service_name: ServiceName = name
            .as_str()
            .try_into()
            .map_err(|e| ice("service name", e))?;
        self.node
            .service_builder(&service_name)
            .publish_subscribe::<[u8]>()
            .user_header::<WireHeader>()
            .enable_safe_overflow(false)
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .max_publishers(2)
            .max_subscribers(6)
            .max_nodes(8)
            .open_or_create()
            .map_err(|e| ice(format!("opening service {name}"), e))
    }

    /// A publisher for `topic`, which this process must own.
    pub fn publisher<M: Message>(&self, topic: Topic<M>) -> Result<Publisher<M>, BusError> {
        let channel = topic.channel();
        debug_assert_eq!(channel.publisher, self.process, "{}", channel.topic);
        let service = self.service(topic.name)?;
        let stop = self.stop.clone();
        let handler = move |info: &BackpressureInfo| {
            if info.elapsed_time > BACKPRESSURE_TIMEOUT
                || stop.load(Ordering::Relaxed) && info.elapsed_time > Duration::from_secs(1)
            {
                BackpressureAction::DiscardDataAndFail
            } else {
                BackpressureAction::Retry
            }
        };
        let port = service
            .publisher_builder()
            .initial_max_slice_len(16 * 1024)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_loaned_samples(2)
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(handler)
            .create()
            .map_err(|e| ice(format!("publisher on {}", topic.name), e))?;
        Ok(Publisher {
            port,
            service,
            channel,
            next_sequence: 0,
            _message: PhantomData,
        })
    }

    /// A typed subscriber for `topic`.
    pub fn subscriber<M: Message>(&self, topic: Topic<M>) -> Result<Subscriber<M>, BusError> {
        Ok(Subscriber {
            raw: self.raw_subscriber(topic.channel())?,
            _message: PhantomData,
        })
    }

    /// An untyped subscriber (the recorder's).
    pub fn raw_subscriber(&self, channel: &'static ChannelInfo) -> Result<RawSubscriber, BusError> {
        let service = self.service(channel.topic)?;
        let port = service
            .subscriber_builder()
            .create()
            .map_err(|e| ice(format!("subscriber on {}", channel.topic), e))?;
        Ok(RawSubscriber {
            port,
            service,
            channel,
        })
    }

    /// Whether `peer`'s iceoryx2 node of this run is gone: `Some("dead")`
    /// when its process ended without closing it (killed; its stale
    /// resources are removed here), `Some("gone")` when there is no node at
    /// all (another survivor removed the dead one first, or the peer ended
    /// normally: callers ask only while they expect the peer to be there).
    pub fn peer_gone(&self, peer: Process) -> Option<&'static str> {
        self.peers_gone(&[peer])[0]
    }

    /// [`Bus::peer_gone`] of each of `peers`, from one listing of the
    /// machine's nodes (each listing reads every node's files: the
    /// coupler's peer checks were a fifth of its CPU at two listings a
    /// check).
    pub fn peers_gone(&self, peers: &[Process]) -> Vec<Option<&'static str>> {
        let names: Vec<String> = peers
            .iter()
            .map(|p| format!("{}-{}", p.name(), self.run_id))
            .collect();
        let mut state: Vec<Option<&'static str>> = vec![Some("gone"); peers.len()];
        let mut left = peers.len();
        let _ = Node::<Ipc>::list(Config::global_config(), |node| {
            let (details, alive) = match &node {
                NodeState::Alive(v) => (v.details().clone(), true),
                NodeState::Dead(v) => (v.details().clone(), false),
                _ => (None, true),
            };
            let name = details.map(|d| d.name().to_string());
            if let Some(k) = names.iter().position(|n| Some(n) == name.as_ref())
                && state[k] == Some("gone")
            {
                if alive {
                    state[k] = None;
                } else {
                    if let NodeState::Dead(v) = node {
                        let _ = v.try_remove_stale_resources();
                    }
                    state[k] = Some("dead");
                }
                left -= 1;
                if left == 0 {
                    return CallbackProgression::Stop;
                }
            }
            CallbackProgression::Continue
        });
        state
    }

    /// The first of `peers` that is gone (see [`Bus::peer_gone`]), checked at
    /// most every [`PEER_CHECK`]; `last` is the caller's time of the last check.
    /// A dead node counts at once; a node merely absent only when it is still
    /// absent at the next check (a node just being created, or a peer whose
    /// last message is still in flight, is not a death).
    pub fn lost_peer_every(
        &self,
        peers: &[Process],
        last: &mut Instant,
    ) -> Option<(Process, &'static str)> {
        if last.elapsed() < PEER_CHECK {
            return None;
        }
        *last = Instant::now();
        let found = peers
            .iter()
            .zip(self.peers_gone(peers))
            .find_map(|(&p, how)| how.map(|how| (p, how)));
        match found {
            Some((p, "gone")) if self.suspect.get() != Some(p) => {
                self.suspect.set(Some(p));
                None
            }
            Some(lost) => Some(lost),
            None => {
                self.suspect.set(None);
                None
            }
        }
    }
}

/// Every iceoryx2 node of `run_id` on this machine, alive or dead, as
/// (process name, alive): what a finished run must not leave behind.
pub fn run_nodes(run_id: &str) -> Vec<(String, bool)> {
    let suffix = format!("-{run_id}");
    let mut found = Vec::new();
    let _ = Node::<Ipc>::list(Config::global_config(), |state| {
        let (details, alive) = match &state {
            NodeState::Alive(v) => (v.details().clone(), true),
            NodeState::Dead(v) => (v.details().clone(), false),
            _ => (None, false),
        };
        if let Some(d) = details {
            let n = d.name().to_string();
            if n.ends_with(&suffix) {
                found.push((n.trim_end_matches(&suffix).to_owned(), alive));
            }
        }
        CallbackProgression::Continue
    });
    found
}

/// Names of the iceoryx2 services of `run_id` that still exist.
pub fn run_services(run_id: &str) -> Vec<String> {
    let prefix = format!("fbagg/{run_id}/");
    let mut found = Vec::new();
    let _ = <Ipc as iceoryx2::service::Service>::list(Config::global_config(), |s| {
        let name = s.static_details.name().to_string();
        if name.starts_with(&prefix) {
            found.push(name);
        }
        CallbackProgression::Continue
    });
    found
}

/// Run ids become part of service and node names: keep them plain.
pub fn validate_run_id(run_id: &str) -> Result<(), BusError> {
    // a leading '-' would be read as a flag by the children's parsers
    let ok = !run_id.is_empty()
        && run_id.len() <= 64
        && run_id.starts_with(|c: char| c.is_ascii_alphanumeric())
        && run_id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if ok {
        Ok(())
    } else {
        Err(BusError::BadRunId(run_id.to_owned()))
    }
}

/// What was sent: the recorder writes exactly this.
#[derive(Debug, Clone)]
pub struct Sent {
    pub header: WireHeader,
    pub postcard: Vec<u8>,
}

pub struct Publisher<M> {
    port: iceoryx2::port::publisher::Publisher<Ipc, [u8], WireHeader>,
    service: Service,
    channel: &'static ChannelInfo,
    next_sequence: u64,
    _message: PhantomData<fn(M)>,
}

impl<M: Message> Publisher<M> {
    pub fn topic(&self) -> &'static str {
        self.channel.topic
    }

    /// Messages sent so far (= the next sequence number).
    pub fn published(&self) -> u64 {
        self.next_sequence
    }

    /// A resumed run's publisher: its next message carries sequence number
    /// `published` (what the checkpoint says was sent before it), so the
    /// channel stays gapless across the resume.
    pub fn resume_at(&mut self, published: u64) {
        self.next_sequence = published;
    }

    /// Waits until every process listed as a subscriber of this channel has
    /// connected, so the first message cannot be missed.
    pub fn wait_for_subscribers(&self, stop: &AtomicBool) -> Result<(), BusError> {
        self.wait_for_subscribers_unless(stop, &mut || None)
    }

    /// As [`Publisher::wait_for_subscribers`], giving up early when
    /// `give_up` says why (e.g. a peer that was to subscribe has exited).
    pub fn wait_for_subscribers_unless(
        &self,
        stop: &AtomicBool,
        give_up: &mut dyn FnMut() -> Option<String>,
    ) -> Result<(), BusError> {
        self.wait_for_subscribers_by(stop, Instant::now() + CONNECT_TIMEOUT, give_up)
    }

    /// As [`Publisher::wait_for_subscribers_unless`], with a deadline that
    /// several waits in a row can share (the error then states the time
    /// really waited).
    pub fn wait_for_subscribers_by(
        &self,
        stop: &AtomicBool,
        deadline: Instant,
        give_up: &mut dyn FnMut() -> Option<String>,
    ) -> Result<(), BusError> {
        let want = self.channel.subscribers.len();
        let waited_from = deadline
            .checked_sub(CONNECT_TIMEOUT)
            .unwrap_or_else(Instant::now);
        loop {
            let have = self.service.dynamic_config().number_of_subscribers();
            if have >= want {
                return Ok(());
            }
            if stop.load(Ordering::Relaxed) {
                return Err(BusError::Stopped {
                    topic: self.channel.topic.into(),
                });
            }
            if let Some(why) = give_up() {
                return Err(BusError::Abandoned {
                    topic: self.channel.topic.into(),
                    why,
                });
            }
            if Instant::now() > deadline {
                let names: Vec<_> = self.channel.subscribers.iter().map(|p| p.name()).collect();
                return Err(BusError::NoSubscriber {
                    topic: self.channel.topic.into(),
                    missing: format!("{} of {}", want - have, names.join(", ")),
                    timeout_s: waited_from.elapsed().as_secs(),
                });
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Sends `msg` stamped with sim time `log_time_ns`; returns what was sent.
    pub fn send(&mut self, log_time_ns: u64, msg: &M) -> Result<Sent, BusError> {
        let postcard = postcard::to_stdvec(msg).map_err(|e| BusError::Codec {
            topic: self.channel.topic.into(),
            detail: e.to_string(),
        })?;
        let header = WireHeader {
            sequence: self.next_sequence,
            log_time_ns,
            publish_time_ns: crate::wall_clock_ns(),
        };
        let mut sample = self
            .port
            .loan_slice_uninit(postcard.len())
            .map_err(|e| ice(format!("loan on {}", self.channel.topic), e))?;
        *sample.user_header_mut() = header;
        let sample = sample.write_from_slice(&postcard);
        match sample.send() {
            Ok(_) => {}
            Err(iceoryx2::port::SendError::UnableToDeliver) => {
                return Err(BusError::Undelivered {
                    topic: self.channel.topic.into(),
                    timeout_s: BACKPRESSURE_TIMEOUT.as_secs(),
                });
            }
            Err(e) => return Err(ice(format!("send on {}", self.channel.topic), e)),
        }
        self.next_sequence += 1;
        Ok(Sent { header, postcard })
    }
}

/// A received message with its header and its bytes as they travelled.
#[derive(Debug, Clone)]
pub struct Received<M> {
    pub header: WireHeader,
    pub message: M,
    pub postcard: Vec<u8>,
}

pub struct RawSubscriber {
    port: iceoryx2::port::subscriber::Subscriber<Ipc, [u8], WireHeader>,
    service: Service,
    channel: &'static ChannelInfo,
}

impl RawSubscriber {
    pub fn channel(&self) -> &'static ChannelInfo {
        self.channel
    }

    /// Connects this subscriber to every publisher of its channel now
    /// (otherwise it connects at its next receive). iceoryx2 0.10 drops,
    /// without an error, what a lossless publisher sends into a full
    /// buffer whose subscriber has not connected yet (its sender sees "no
    /// connected receiver" and skips it), so a publisher must not send a
    /// buffer's worth before its subscribers have connected: see
    /// [`crate::messages::LifecycleEvent::Attached`].
    pub fn connect(&self) -> Result<(), BusError> {
        self.port
            .update_connections()
            .map_err(|e| ice(format!("connecting on {}", self.channel.topic), e))
    }

    /// Publishers of this channel now.
    pub fn publishers(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    /// The next message's header and postcard bytes, if one is waiting.
    pub fn try_recv(&self) -> Result<Option<Sent>, BusError> {
        let sample = self
            .port
            .receive()
            .map_err(|e| ice(format!("receive on {}", self.channel.topic), e))?;
        Ok(sample.map(|s| Sent {
            header: *s.user_header(),
            postcard: s.payload().to_vec(),
        }))
    }
}

pub struct Subscriber<M> {
    raw: RawSubscriber,
    _message: PhantomData<fn() -> M>,
}

impl<M: Message> Subscriber<M> {
    /// See [`RawSubscriber::connect`].
    pub fn connect(&self) -> Result<(), BusError> {
        self.raw.connect()
    }

    /// Publishers of this channel now.
    pub fn publishers(&self) -> usize {
        self.raw.publishers()
    }

    pub fn try_recv(&self) -> Result<Option<Received<M>>, BusError> {
        let Some(sent) = self.raw.try_recv()? else {
            return Ok(None);
        };
        let message = postcard::from_bytes(&sent.postcard).map_err(|e| BusError::Codec {
            topic: self.raw.channel.topic.into(),
            detail: e.to_string(),
        })?;
        Ok(Some(Received {
            header: sent.header,
            message,
            postcard: sent.postcard,
        }))
    }
}

/// Decodes the postcard bytes of a message received raw.
pub fn decode<M: Message>(topic: &str, bytes: &[u8]) -> Result<M, BusError> {
    postcard::from_bytes(bytes).map_err(|e| BusError::Codec {
        topic: topic.into(),
        detail: e.to_string(),
    })
}

/// The postcard bytes of a message, as they travel on the bus.
pub fn encode<M: Message>(msg: &M) -> Result<Vec<u8>, postcard::Error> {
    postcard::to_stdvec(msg)
}
