//! The channel table: every topic, its message type, its one publisher and the
//! processes that must be subscribed before anything is published on it.
//!
//! Each channel has exactly one publisher, so its sequence numbers are gapless
//! and a recording can prove that nothing was lost.

use std::marker::PhantomData;

use schemars::JsonSchema;
use serde::{Serialize, de::DeserializeOwned};

use crate::messages::*;

/// The three programs of the co-simulation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Process {
    Micro,
    Coupler,
    Macro,
}

impl Process {
    pub const ALL: [Process; 3] = [Process::Micro, Process::Coupler, Process::Macro];

    pub fn name(self) -> &'static str {
        match self {
            Process::Micro => "micro-dpm",
            Process::Coupler => "coupler",
            Process::Macro => "macro-pbe",
        }
    }
}

/// A message type that travels on the bus and into recordings.
pub trait Message: Serialize + DeserializeOwned + JsonSchema + Clone + 'static {
    /// Schema name in MCAP, e.g. `fbagg.StatsWindow`.
    const SCHEMA_NAME: &'static str;
}

macro_rules! message {
    ($($t:ident),*) => {$(
        impl Message for $t {
            const SCHEMA_NAME: &'static str = concat!("fbagg.", stringify!($t));
        }
    )*};
}
message!(
    RunDescription,
    StatsWindow,
    KernelUpdate,
    PsdSnapshot,
    Comparison,
    Lifecycle
);

impl Message for crate::foxglove::Grid {
    const SCHEMA_NAME: &'static str = "foxglove.Grid";
}
impl Message for crate::foxglove::PointCloud {
    const SCHEMA_NAME: &'static str = "foxglove.PointCloud";
}
impl Message for crate::foxglove::Log {
    const SCHEMA_NAME: &'static str = "foxglove.Log";
}

/// A typed topic name.
pub struct Topic<M> {
    pub name: &'static str,
    _message: PhantomData<fn() -> M>,
}

impl<M> Clone for Topic<M> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<M> Copy for Topic<M> {}

impl<M: Message> Topic<M> {
    const fn new(name: &'static str) -> Self {
        Topic {
            name,
            _message: PhantomData,
        }
    }

    /// The channel table entry of this topic.
    pub fn channel(&self) -> &'static ChannelInfo {
        channel(self.name).expect("every typed topic is in CHANNELS")
    }
}

pub const RUN: Topic<RunDescription> = Topic::new("/micro/run");
pub const STATS: Topic<StatsWindow> = Topic::new("/micro/stats");
pub const MICRO_LIFECYCLE: Topic<Lifecycle> = Topic::new("/micro/lifecycle");
pub const KERNEL: Topic<KernelUpdate> = Topic::new("/coupler/kernel");
pub const COMPARISON: Topic<Comparison> = Topic::new("/coupler/comparison");
pub const COUPLER_LIFECYCLE: Topic<Lifecycle> = Topic::new("/coupler/lifecycle");
pub const PSD: Topic<PsdSnapshot> = Topic::new("/macro/psd");
pub const MACRO_LIFECYCLE: Topic<Lifecycle> = Topic::new("/macro/lifecycle");
/// Recorded by the coupler only (not on the bus): Foxglove's native types.
pub const COLLISION_GRID: Topic<crate::foxglove::Grid> = Topic::new("/foxglove/collisions");
pub const LOG: Topic<crate::foxglove::Log> = Topic::new("/foxglove/log");
/// The bed's particles at the scene's snapshot rate (bed scenes only).
pub const PARTICLES: Topic<crate::foxglove::PointCloud> = Topic::new("/micro/particles");
/// The bed's gas (porosity, speed, pressure) with each particle snapshot.
pub const GAS: Topic<crate::foxglove::Grid> = Topic::new("/micro/gas");

/// The lifecycle topic of a process.
pub fn lifecycle_topic(process: Process) -> Topic<Lifecycle> {
    match process {
        Process::Micro => MICRO_LIFECYCLE,
        Process::Coupler => COUPLER_LIFECYCLE,
        Process::Macro => MACRO_LIFECYCLE,
    }
}

/// Untyped description of a channel, for the recorder and readers.
pub struct ChannelInfo {
    pub topic: &'static str,
    pub schema_name: &'static str,
    pub publisher: Process,
    /// Processes that subscribe; the publisher waits for all of them.
    pub subscribers: &'static [Process],
    /// JSON schema of the message (Foxglove subset).
    pub json_schema: fn() -> serde_json::Value,
    /// postcard bytes (bus) to JSON bytes (MCAP).
    pub postcard_to_json: fn(&[u8]) -> Result<Vec<u8>, String>,
}

fn postcard_to_json<M: Message>(bytes: &[u8]) -> Result<Vec<u8>, String> {
    let msg: M = postcard::from_bytes(bytes).map_err(|e| e.to_string())?;
    serde_json::to_vec(&msg).map_err(|e| e.to_string())
}

const fn info<M: Message>(
    topic: Topic<M>,
    publisher: Process,
    subscribers: &'static [Process],
) -> ChannelInfo {
    ChannelInfo {
        topic: topic.name,
        schema_name: M::SCHEMA_NAME,
        publisher,
        subscribers,
        json_schema: crate::jsonschema::schema_for::<M>,
        postcard_to_json: postcard_to_json::<M>,
    }
}

use Process::{Coupler, Macro, Micro};

/// Every channel of a run.
pub static CHANNELS: [ChannelInfo; 12] = [
    info(RUN, Micro, &[Coupler, Macro]),
    info(STATS, Micro, &[Coupler]),
    info(MICRO_LIFECYCLE, Micro, &[Coupler]),
    info(KERNEL, Coupler, &[Macro]),
    info(COMPARISON, Coupler, &[]),
    info(COUPLER_LIFECYCLE, Coupler, &[Micro, Macro]),
    info(PSD, Macro, &[Coupler]),
    info(MACRO_LIFECYCLE, Macro, &[Coupler]),
    info(COLLISION_GRID, Coupler, &[]),
    info(LOG, Coupler, &[]),
    info(PARTICLES, Micro, &[Coupler]),
    info(GAS, Micro, &[Coupler]),
];

/// The channel table entry for a topic name.
pub fn channel(topic: &str) -> Option<&'static ChannelInfo> {
    CHANNELS.iter().find(|c| c.topic == topic)
}

/// Channels a process publishes.
pub fn published_by(process: Process) -> impl Iterator<Item = &'static ChannelInfo> {
    CHANNELS.iter().filter(move |c| c.publisher == process)
}
