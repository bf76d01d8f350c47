//! Recordings as Foxglove and Lichtblick read them: through `@mcap/core`'s
//! indexed reader, whose timeline runs from the earliest chunk's start to
//! the latest chunk's end. Every segment of a split run must start its
//! timeline at its first message (a chunk of channel declarations alone
//! spans t = 0 and used to start every later segment at 0), every payload
//! must parse, a run split by duration holds each span in its own segment,
//! and a well-mixed run declares no bed channel (and its layout shows no
//! bed panel).

mod common;

use std::collections::BTreeMap;

use common::{assert_indexed_spans, indexed_views, live_command, repo, run_ok, scratch};
use schemas::reader::Recording;

#[test]
fn every_segment_of_a_split_run_spans_its_own_messages() {
    let dir = scratch("foxglove-index");
    let run = dir.join("run");
    run_ok(
        live_command(
            &repo().join("scenes/pseudo3d-mini.toml"),
            &run,
            &format!("fox-index-{}", std::process::id()),
        )
        .args(["--split-duration", "0.1"]),
    );
    let files = schemas::recording::segments(&run);
    assert!(files.len() >= 4, "{} segments", files.len());
    assert_indexed_spans(&files, "split mini run");
    // cut on simulated time: each segment holds whole 0.1 s spans from its
    // first message's, and no message of the next one's (a late snapshot
    // goes where its time says, not where it arrived)
    let d_ns: u64 = 100_000_000;
    let views = indexed_views(&files);
    let ns = |x: &Option<String>| x.as_deref().unwrap().parse::<u64>().unwrap();
    for pair in views.windows(2) {
        let next_start = ns(&pair[1].first_ns) / d_ns * d_ns;
        assert_eq!(
            ns(&pair[1].first_ns) % d_ns,
            0,
            "{} does not begin on a 0.1 s boundary",
            pair[1].file
        );
        assert!(
            ns(&pair[0].last_ns) < next_start,
            "{} ends at {} ns, inside {}'s span from {next_start} ns",
            pair[0].file,
            ns(&pair[0].last_ns),
            pair[1].file
        );
    }
    // every message is read by the app's reader: its counts are ours
    let mut theirs: BTreeMap<String, u64> = BTreeMap::new();
    for v in indexed_views(&files) {
        for (topic, n) in v.channels {
            *theirs.entry(topic).or_default() += n;
        }
    }
    let rec = Recording::open(&run).unwrap();
    let mut ours: BTreeMap<String, u64> = BTreeMap::new();
    for e in &rec.entries {
        *ours.entry(e.topic.clone()).or_default() += 1;
    }
    assert_eq!(theirs, ours, "@mcap/core and the project's reader disagree");
    for bed in ["/micro/particles", "/micro/gas"] {
        assert!(ours.contains_key(bed), "the mini bed recorded no {bed}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_well_mixed_recording_declares_no_bed_channel() {
    let dir = scratch("foxglove-well-mixed");
    let run = dir.join("run");
    run_ok(&mut live_command(
        &repo().join("scenes/quickstart.toml"),
        &run,
        &format!("fox-wm-{}", std::process::id()),
    ));
    let file = run.join("run.mcap");
    assert_indexed_spans(std::slice::from_ref(&file), "quickstart");
    let v = indexed_views(&[file]).remove(0);
    for bed in ["/micro/particles", "/micro/gas"] {
        assert!(
            !v.declared.iter().any(|t| t == bed),
            "a well-mixed recording declares {bed}: {:?}",
            v.declared
        );
    }
    assert!(v.declared.iter().any(|t| t == "/micro/stats"));
    // nor does its layout show a bed: no bed panel placed or configured,
    // and every panel it places reads a channel the recording has
    let layout: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("foxglove-layout.json")).unwrap()).unwrap();
    let text = layout.to_string();
    for bed in schemas::foxglove_layout::BED_PANELS {
        assert!(
            !text.contains(&format!("\"{bed}\"")),
            "{bed} in the well-mixed layout"
        );
    }
    for topic in [
        "/micro/particles",
        "/micro/gas",
        "/micro/stats.pressure_drop_pa",
    ] {
        assert!(!text.contains(topic), "{topic} in the well-mixed layout");
    }
    assert!(text.contains("Plot!eta") && text.contains("3D!collisions"));
    let _ = std::fs::remove_dir_all(&dir);
}
