//! The hard-sphere step's events in time order: a calendar of buckets over
//! the step [docs/model.md §2.3].
//!
//! Every event of a step falls in [0, dt], and an event is only ever
//! queued at or after the time of the one just taken out. So the step is
//! cut into equal buckets, an event goes into the bucket of its time, and
//! each bucket is a small binary heap: the queue pops in exactly the order
//! of one heap over all events (time, then particle, then partner), but a
//! pop or push works on a heap of a few events, not of thousands, and
//! stays in cache.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// One queued event: particle `i` meets `j` at time `t` within the step.
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone, Copy, PartialEq)]
pub(crate) struct Event {
    pub t: f64,
    pub i: u32,
    /// Partner, or `WALL + 2·axis + side` for a wall.
    pub j: u32,
    /// The collision counters of i and j it was predicted with.
    pub ci: u32,
    pub cj: u32,
}

impl Eq for Event {}
/// Reversed (a max-heap pops the earliest): time, then particle, then partner.
impl Ord for Event {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .t
            .total_cmp(&self.t)
            .then_with(|| other.i.cmp(&self.i))
            .then_with(|| other.j.cmp(&self.j))
    }
}
impl PartialOrd for Event {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// Events in time order over one step (see the module's text).
#[derive(Debug, Default)]
pub(crate) struct EventQueue {
    buckets: Vec<BinaryHeap<Event>>,
    /// Buckets per second of step time.
    per_s: f64,
    /// The bucket popped from; none before it holds an event.
    current: usize,
}

/// Events per bucket the calendar is sized for.
const EVENTS_PER_BUCKET: usize = 4;

impl EventQueue {
    /// A queue for a step of length `dt_s` holding `first` (the step's
    /// first events), with room for about `expected` events at once
    /// (buckets are kept from step to step).
    pub fn start(&mut self, dt_s: f64, expected: usize, first: Vec<Event>) {
        let n = (expected / EVENTS_PER_BUCKET).max(1);
        self.buckets.resize_with(n, BinaryHeap::new);
        for b in &mut self.buckets {
            b.clear();
        }
        self.per_s = if dt_s > 0.0 { n as f64 / dt_s } else { 0.0 };
        self.current = 0;
        for e in first {
            self.push(e);
        }
    }

    /// Queues `e`, which must not come before the event last popped.
    #[inline]
    pub fn push(&mut self, e: Event) {
        // `as` saturates: a negative or NaN time goes to bucket 0; a time at
        // or past the step's end to the last bucket
        let b = ((e.t * self.per_s) as usize)
            .min(self.buckets.len().saturating_sub(1))
            .max(self.current);
        if let Some(bucket) = self.buckets.get_mut(b) {
            bucket.push(e);
        } else {
            self.buckets.push(BinaryHeap::from(vec![e]));
        }
    }

    /// The earliest event, taken out.
    #[inline]
    pub fn pop(&mut self) -> Option<Event> {
        while let Some(bucket) = self.buckets.get_mut(self.current) {
            if let Some(e) = bucket.pop() {
                return Some(e);
            }
            self.current += 1;
        }
        None
    }

    fn events(&self) -> impl Iterator<Item = &Event> {
        self.buckets.iter().flat_map(|b| b.iter())
    }
}

/// Saved as the list of its events (a bed between steps has none), the
/// form a binary heap of events has: older checkpoints read unchanged.
impl serde::Serialize for EventQueue {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.events().collect::<Vec<_>>())
    }
}

impl<'de> serde::Deserialize<'de> for EventQueue {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let events = Vec::<Event>::deserialize(d)?;
        // one bucket: in order whatever their times (a step's start
        // replaces them)
        Ok(EventQueue {
            buckets: vec![BinaryHeap::from(events)],
            per_s: 0.0,
            current: 0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;

    /// Pushes and pops as a step does (each push at or after the last pop,
    /// ties in time included) give the one heap's order exactly.
    #[test]
    fn the_calendar_pops_in_the_order_of_one_heap() {
        let mut rng = Pcg64::seed_from_u64(11);
        let dt = 1e-4;
        for expected in [1, 3, 40, 1000] {
            let first: Vec<Event> = (0..200)
                .map(|k| Event {
                    // a coarse time grid makes ties in t common; the
                    // particle numbers are unique, so the order is total
                    t: (rng.random_range(0..50) as f64) * dt / 50.0,
                    i: k,
                    j: rng.random_range(0..300),
                    ci: 0,
                    cj: 0,
                })
                .collect();
            let mut heap = BinaryHeap::from(first.clone());
            let mut cal = EventQueue::default();
            cal.start(dt, expected, first);
            let mut popped = 0;
            let mut serial = 200;
            while let Some(want) = heap.pop() {
                let got = cal.pop();
                assert_eq!(got, Some(want), "pop {popped} with {expected} expected");
                popped += 1;
                // sometimes queue more (half an event a pop on average, so
                // the queue drains), never before now; some past the end
                for _ in 0..rng.random_range(0..2) {
                    let e = Event {
                        t: (want.t + rng.random_range(0..10) as f64 * dt / 50.0).min(dt * 1.01),
                        i: serial,
                        j: rng.random_range(0..300),
                        ci: 1,
                        cj: 1,
                    };
                    serial += 1;
                    heap.push(e);
                    cal.push(e);
                }
            }
            assert_eq!(cal.pop(), None);
            assert!(popped > 200);
        }
    }

    #[test]
    fn a_saved_queue_reads_as_a_saved_heap_and_back() {
        let events: Vec<Event> = (0..5)
            .map(|k| Event {
                t: k as f64 * 1e-5,
                i: k,
                j: k + 1,
                ci: 2,
                cj: 3,
            })
            .collect();
        let heap = BinaryHeap::from(events.clone());
        let mut cal = EventQueue::default();
        cal.start(1e-4, 8, events);
        let bytes = postcard::to_allocvec(&cal).unwrap();
        let mut as_heap: BinaryHeap<Event> = postcard::from_bytes(&bytes).unwrap();
        let mut back: EventQueue =
            postcard::from_bytes(&postcard::to_allocvec(&heap).unwrap()).unwrap();
        for _ in 0..5 {
            let e = as_heap.pop();
            assert!(e.is_some());
            assert_eq!(back.pop(), e);
        }
        assert_eq!(back.pop(), None);
    }
}
