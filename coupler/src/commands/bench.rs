//! `coupler bench-recorder`: how many messages per second the recorder takes.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use schemas::bus::{Sent, WireHeader};
use schemas::messages::{ClassCount, PairCount, StatsWindow};
use schemas::recording::{FileSink, RecordSink, RecordedMessage};
use schemas::topics::STATS;

/// A statistics window of the size a 10-class bed produces.
fn window(k: u32) -> StatsWindow {
    let counts: Vec<ClassCount> = (1..=10)
        .map(|c| ClassCount {
            class: c,
            count: 1500 - 10 * c as u64 + k as u64,
        })
        .collect();
    let pairs = (1..=10)
        .flat_map(|i| {
            (i..=10).map(move |j| PairCount {
                i,
                j,
                collisions: 1000 + (i * j) as u64,
                aggregations: 1,
                refusals: 0,
            })
        })
        .collect();
    StatsWindow {
        window: k,
        t0_s: k as f64 * 0.1,
        t1_s: (k + 1) as f64 * 0.1,
        counts_t0: counts.clone(),
        merges: vec![],
        pairs,
        counts_t1: counts,
        bed_volume_m3: 6e-5,
        mean_bed_height_m: 0.06,
        pressure_drop_pa: 0.0,
        events: 1_000_000,
        wall_s: 0.01,
        cpu_s: 0.0,
    }
}

/// Writes `messages` stats windows through the file sink into `out` (or a
/// temporary file, removed at the end) and prints the rate as JSON.
pub fn bench_recorder(messages: u32, out: Option<PathBuf>) -> Result<()> {
    let keep = out.is_some();
    let path = &out.unwrap_or_else(|| {
        std::env::temp_dir().join(format!("fbagg-bench-recorder-{}.mcap", std::process::id()))
    });
    let channel = STATS.channel();
    let sent: Vec<Sent> = (0..messages)
        .map(|k| Sent {
            header: WireHeader {
                sequence: k as u64,
                log_time_ns: schemas::sim_time_ns(k as f64 * 0.1),
                publish_time_ns: 0,
            },
            postcard: postcard_bytes(&window(k)),
        })
        .collect();
    let started = Instant::now();
    let mut sink = FileSink::create(path)?;
    let mut json_bytes = 0usize;
    for s in &sent {
        let m = RecordedMessage::from_sent(channel, s)?;
        json_bytes += m.json.len();
        sink.message(m)?;
    }
    sink.finish()?;
    let wall = started.elapsed().as_secs_f64();
    let size = std::fs::metadata(path)?.len();
    println!(
        "{{\"messages\": {messages}, \"wall_s\": {wall:.4}, \"messages_per_s\": {:.0}, \"json_mb\": {:.2}, \"file_mb\": {:.2}}}",
        messages as f64 / wall,
        json_bytes as f64 / 1e6,
        size as f64 / 1e6
    );
    if !keep {
        std::fs::remove_file(path)?;
    }
    Ok(())
}

fn postcard_bytes(w: &StatsWindow) -> Vec<u8> {
    schemas::bus::encode(w).expect("a window encodes")
}

/// `coupler bench-estimators`: wall time of one window through the online
/// estimators (tally, exposures, η, K0 and their intervals, the rate fits,
/// the collision surface) at the study's scale and beyond. Each row feeds
/// nine windows of its scale, then times the tenth (median of `repeats`).
pub fn bench_estimators(repeats: u32, json: bool, only_classes: Option<u32>) -> Result<()> {
    use coupler::estimators::feed::Feeder;
    use coupler::synthetic::{Scale, window};
    let v0_m3 = 1.0e-9;
    let volume_m3 = 1.0e-3;
    let mut rows = Vec::new();
    for &classes in &[14u32, 44, 140] {
        if only_classes.is_some_and(|c| c != classes) {
            continue;
        }
        for &collisions in &[10_000_000u64, 100_000_000, 1_000_000_000] {
            for &aggregations in &[0u64, 10_000, 1_000_000] {
                let scale = Scale {
                    classes,
                    collisions,
                    aggregations,
                };
                let windows: Vec<StatsWindow> = (0..10)
                    .map(|k| window(k, scale, v0_m3, volume_m3))
                    .collect();
                let mut times = Vec::new();
                for _ in 0..repeats.max(1) {
                    let mut feeder = Feeder::new(v0_m3, 0.0);
                    for w in &windows[..9] {
                        feeder.window(w);
                    }
                    let t = Instant::now();
                    let (update, _) = feeder.window(&windows[9]);
                    times.push(t.elapsed().as_secs_f64());
                    std::hint::black_box(update);
                }
                times.sort_by(f64::total_cmp);
                let ms = 1e3 * times[times.len() / 2];
                let pairs = classes * (classes + 1) / 2;
                rows.push((pairs, collisions, aggregations, ms));
            }
        }
    }
    if json {
        let v: Vec<serde_json::Value> = rows
            .iter()
            .map(|&(p, c, a, ms)| {
                serde_json::json!({"pairs": p, "collisions_per_window": c, "aggregations_per_window": a, "ms_per_window": ms})
            })
            .collect();
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!(
            "one window through the estimators (median of {repeats}, after 9 windows of the same scale)"
        );
        println!(
            "{:>7} {:>14} {:>14} {:>12}",
            "pairs", "collisions", "aggregations", "ms/window"
        );
        for (p, c, a, ms) in rows {
            println!("{p:>7} {c:>14.0e} {a:>14.0e} {ms:>12.3}");
        }
    }
    Ok(())
}
