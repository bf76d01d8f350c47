//! More windows than a subscriber buffer holds (256): 600 windows of the
//! quickstart scene through the live loop. The coupler keeps at most 128
//! kernel updates ahead of the PSD snapshots; before that flow control a
//! fast micro side filled both buffers and deadlocked the coupler and
//! macro-pbe (exit 2 after 5 s with 0–266 of 600 snapshots recorded).

use schemas::messages::{KernelUpdate, PsdSnapshot, StatsWindow};
use schemas::reader::Recording;
use schemas::topics::{COMPARISON, KERNEL, PSD, STATS};

mod common;
use common::{repo, scratch};

#[test]
fn six_hundred_windows_all_arrive_and_replay() {
    let dir = scratch("many-windows");
    let text = std::fs::read_to_string(repo().join("scenes/quickstart.toml")).unwrap();
    let scene = dir.join("many.toml");
    std::fs::write(&scene, text.replace("window_s = 0.5", "window_s = 0.01")).unwrap();
    let out = dir.join("run");
    common::live(&scene, &out, &format!("many-{}", std::process::id()));
    let mcap = out.join("run.mcap");
    let rec = Recording::open(&mcap).unwrap();
    common::assert_gapless(&rec, "600 windows");
    let stats: Vec<StatsWindow> = rec.payloads(STATS).unwrap();
    let kernel: Vec<KernelUpdate> = rec.payloads(KERNEL).unwrap();
    let psd: Vec<PsdSnapshot> = rec.payloads(PSD).unwrap();
    assert_eq!((stats.len(), kernel.len(), psd.len()), (600, 600, 600));
    assert_eq!(
        rec.entries
            .iter()
            .filter(|e| e.topic == COMPARISON.name)
            .count(),
        600
    );
    assert!(psd.iter().enumerate().all(|(k, p)| p.window == k as u32));
    common::assert_replays_bit_for_bit(&mcap);
    let _ = std::fs::remove_dir_all(&dir);
}
