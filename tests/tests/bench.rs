//! `micro-dpm bench --json`: its figures agree with each other (rates
//! times wall time give the counts, the phases add up to no more than the
//! wall time, the events' time per collision is their time over the
//! collisions), and the run it times does not depend on the number of
//! threads.

use std::process::Command;

mod common;
use common::{bin, repo, run_ok as run};

fn bench(threads: usize) -> serde_json::Value {
    let out = run(Command::new(bin("micro-dpm"))
        .arg("bench")
        .arg(repo().join("scenes/pseudo3d-mini.toml"))
        .args(["--sim-time", "0.05", "--json"])
        .env("RAYON_NUM_THREADS", threads.to_string()));
    serde_json::from_slice(&out.stdout).expect("bench --json prints one JSON object")
}

fn num(v: &serde_json::Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} missing in {v}"))
}

#[test]
fn the_bench_figures_agree_and_do_not_depend_on_the_thread_count() {
    let one = bench(1);
    assert_eq!(num(&one, "threads"), 1.0);
    assert_eq!(num(&one, "particles"), 1500.0);
    assert_eq!(num(&one, "sim_s"), 0.05);
    let wall = num(&one, "wall_s");
    // 500 flow steps of 1e-4 s; rates are printed to 5 significant digits
    // and the wall time to the ms
    let steps = 0.05 / 1e-4;
    let close = |rate: f64, count: f64| ((rate * wall) / count - 1.0).abs() < 1e-4 + 6e-4 / wall;
    assert!(
        close(num(&one, "particle_steps_per_s"), 1500.0 * steps),
        "{one}"
    );
    let (pairs, walls) = (num(&one, "collisions"), num(&one, "wall_collisions"));
    assert!(pairs > 1000.0 && walls > 100.0, "{one}");
    assert!(close(num(&one, "collisions_per_s"), pairs), "{one}");
    // phases in ms: their sum and the rest make the wall time
    let phases = one["phases_s"].as_object().unwrap();
    for name in [
        "kick",
        "list_build",
        "prediction",
        "events",
        "porosity",
        "gas",
        "other",
    ] {
        assert!(phases[name].as_f64().unwrap() >= 0.0, "{name} in {one}");
    }
    let sum: f64 = phases.values().map(|t| t.as_f64().unwrap()).sum();
    assert!(
        (sum - wall).abs() < 8e-3,
        "phases {sum} s against wall {wall} s"
    );
    let events = phases["events"].as_f64().unwrap();
    let per = num(&one, "events_us_per_collision");
    assert!(per > 0.0);
    assert!(
        (per * 1e-6 * (pairs + walls) - events).abs() < 6e-4,
        "{one}"
    );
    // every collision pops its own event, and the stale ones are extra
    let popped = num(&one, "events_popped");
    assert!(
        popped >= pairs + walls && popped < 4.0 * (pairs + walls),
        "{one}"
    );
    assert!(num(&one, "neighbours_per_particle") > 1.0, "{one}");
    // the same run with two threads: every count the same
    let two = bench(2);
    assert_eq!(num(&two, "threads"), 2.0);
    for key in [
        "collisions",
        "wall_collisions",
        "list_builds",
        "events_popped",
        "neighbours_per_particle",
        "pressure_drop_pa",
        "wall_support_pa",
    ] {
        assert_eq!(one[key], two[key], "{key}");
    }
}
