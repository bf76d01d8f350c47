//! Lifecycle messages: how each process says it started, finished or failed.

use crate::bus::{Bus, BusError, Publisher, Sent};
use crate::messages::{Lifecycle, LifecycleEvent, TopicCount};
use crate::topics::{Process, lifecycle_topic};

/// A process's lifecycle channel.
pub struct LifecyclePublisher {
    process: Process,
    version: &'static str,
    publisher: Publisher<Lifecycle>,
}

impl LifecyclePublisher {
    pub fn new(bus: &Bus, version: &'static str) -> Result<Self, BusError> {
        Ok(LifecyclePublisher {
            process: bus.process(),
            version,
            publisher: bus.publisher(lifecycle_topic(bus.process()))?,
        })
    }

    pub fn publisher(&self) -> &Publisher<Lifecycle> {
        &self.publisher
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
        };
        self.publisher.send(crate::sim_time_ns(sim_time_s), &msg)
    }
}
