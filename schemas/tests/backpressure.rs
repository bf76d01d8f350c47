//! No silent loss: a deliberately slow subscriber makes the publisher wait,
//! and every message still arrives, in order; a subscriber that stops
//! taking anything makes the publisher give up with an error after the
//! backpressure timeout instead of hanging forever. The subscriber
//! connects before the publisher bursts (see `RawSubscriber::connect`):
//! without that, under CPU contention, iceoryx2 0.10 dropped everything
//! past the first buffer (256 of 768 arrived) while every send returned Ok.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use schemas::bus::{BACKPRESSURE_TIMEOUT, Bus, BusError, SUBSCRIBER_BUFFER};
use schemas::messages::{Lifecycle, LifecycleEvent};
use schemas::topics::{MICRO_LIFECYCLE, Process};

fn message(k: u64) -> Lifecycle {
    Lifecycle {
        process: "micro-dpm".into(),
        event: LifecycleEvent::Heartbeat,
        version: "test".into(),
        sim_time_s: k as f64,
        wall_time_ns: k,
        reason: String::new(),
        published: vec![],
        scene: String::new(),
    }
}

#[test]
fn a_slow_subscriber_loses_nothing_and_a_stuck_one_cannot_hang_the_publisher() {
    let run_id = format!("bp-{}", std::process::id());
    let stop = Arc::new(AtomicBool::new(false));
    let total = 3 * SUBSCRIBER_BUFFER as u64;
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let (connected_tx, connected_rx) = std::sync::mpsc::channel();
    let (stuck_tx, stuck_rx) = std::sync::mpsc::channel::<()>();
    let (id, flag) = (run_id.clone(), stop.clone());
    // the subscriber: slow for `total` messages, then stuck (alive, reading nothing)
    let reader = std::thread::spawn(move || {
        let bus = Bus::new(Process::Coupler, &id, flag).unwrap();
        let sub = bus.subscriber(MICRO_LIFECYCLE).unwrap();
        ready_tx.send(()).unwrap();
        // connect as soon as the publisher exists, as the coupler does on a
        // peer's `started` (iceoryx2 0.10 drops what is sent into a full
        // buffer before the subscriber has connected)
        while sub.publishers() == 0 {
            std::thread::sleep(Duration::from_micros(50));
        }
        sub.connect().unwrap();
        connected_tx.send(()).unwrap();
        let mut got = Vec::new();
        // bounded: a lost message must fail the test, not hang it
        let deadline = Instant::now() + Duration::from_secs(60);
        while (got.len() as u64) < total && Instant::now() < deadline {
            match sub.try_recv().unwrap() {
                Some(m) => {
                    got.push(m.header.sequence);
                    std::thread::sleep(Duration::from_micros(300));
                }
                None => std::thread::sleep(Duration::from_micros(50)),
            }
        }
        // keep the port open without reading until the publisher has given up
        let _ = stuck_rx.recv_timeout(Duration::from_secs(30));
        got
    });
    ready_rx.recv().unwrap();
    let bus = Bus::new(Process::Micro, &run_id, stop.clone()).unwrap();
    let mut publisher = bus.publisher(MICRO_LIFECYCLE).unwrap();
    publisher.wait_for_subscribers(&stop).unwrap();
    connected_rx.recv().unwrap();
    let started = Instant::now();
    for k in 0..total {
        publisher.send(k, &message(k)).unwrap();
    }
    let slow_publish = started.elapsed();
    // now fill the stuck subscriber's buffer; one send past it must fail, not hang
    let mut failed = None;
    let t0 = Instant::now();
    for k in total..total + SUBSCRIBER_BUFFER as u64 + 2 {
        if let Err(e) = publisher.send(k, &message(k)) {
            failed = Some((e, t0.elapsed()));
            break;
        }
    }
    stuck_tx.send(()).unwrap();
    let got = reader.join().unwrap();
    assert_eq!(
        got,
        (0..total).collect::<Vec<_>>(),
        "the slow subscriber missed or reordered messages"
    );
    // the publisher waited for the slow reader (it would take < 50 ms unthrottled)
    assert!(
        slow_publish > Duration::from_millis(100),
        "no backpressure: {slow_publish:?}"
    );
    let (err, after) = failed.expect("a stuck subscriber must make a send fail");
    assert!(matches!(err, BusError::Undelivered { .. }), "{err}");
    assert!(
        after >= BACKPRESSURE_TIMEOUT && after < BACKPRESSURE_TIMEOUT + Duration::from_secs(3),
        "gave up after {after:?}"
    );
}
