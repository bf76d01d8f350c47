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
        .args(["--end", "0.05", "--json"])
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
        // each phase runs every flow step of a bed, so a timer that no
        // longer sees its phase reads 0 here ("other" is the rest, ≥ 0)
        let t = phases[name].as_f64().unwrap();
        assert!(
            if name == "other" { t >= 0.0 } else { t > 0.0 },
            "{name} in {one}"
        );
    }
    // the timed phases cover the step: what no phase timer saw ("other",
    // the wall time less the phases; measured 0.6 % of it) stays under
    // 10 %, so a phase that stops being timed fails here, and the timed
    // phases never add up to more than the wall time (to its ms rounding)
    let timed: f64 = phases
        .iter()
        .filter(|(name, _)| name.as_str() != "other")
        .map(|(_, t)| t.as_f64().unwrap())
        .sum();
    assert!(
        timed <= wall + 8e-3,
        "phases {timed} s against wall {wall} s"
    );
    let other = phases["other"].as_f64().unwrap();
    assert!(other <= 0.1 * wall + 2e-3, "untimed {other} s of {wall} s");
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
    // a pair collision predicts both partners anew, a wall contact, a merge
    // and a stale partner one, an event stale itself none
    let predictions = num(&one, "predictions");
    assert!(
        predictions >= pairs + walls && predictions <= popped + pairs,
        "{one}"
    );
    assert!(num(&one, "partners_tested") > predictions, "{one}");
    assert!(num(&one, "first_pass_tests") > 0.0, "{one}");
    // the same run with two threads: every count the same
    let two = bench(2);
    assert_eq!(num(&two, "threads"), 2.0);
    for key in [
        "collisions",
        "wall_collisions",
        "list_builds",
        "events_popped",
        "predictions",
        "partners_tested",
        "first_pass_tests",
        "neighbours_per_particle",
        "pressure_drop_pa",
        "wall_support_pa",
    ] {
        assert_eq!(one[key], two[key], "{key}");
    }
}

/// `macro-pbe bench`: the work-precision study prints a line per run and
/// time (3 kernels × 2 methods × 4 grids × 3 tolerances × 2 times), each
/// with its moments; none fails; volume is kept to round-off (on the grid
/// plus off it); and on every kernel and time cell average's error falls
/// from the r = 2 grid to the r = 2^(1/4) one at the tightest tolerance;
/// the exact discrete right-hand side by FFT equals the pair table's on
/// every grid length timed; `--chart-from` draws the same chart from the
/// saved lines.
#[test]
#[ignore = "slow: ~16 s, every method of the PBE at several tolerances"]
fn the_work_precision_study_reports_every_run_with_its_moments() {
    let dir = common::scratch("macro-pbe-bench");
    let out = run(Command::new(bin("macro-pbe"))
        .args(["bench", "--json", "--out"])
        .arg(&dir));
    let lines: Vec<serde_json::Value> = String::from_utf8(out.stdout.clone())
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(
        lines.iter().all(|l| l.get("failed").is_none()),
        "a run failed"
    );
    let runs: Vec<&serde_json::Value> = lines
        .iter()
        .filter(|l| l.get("aggregated").is_some())
        .collect();
    assert_eq!(runs.len(), 3 * 2 * 4 * 3 * 2);
    for r in &runs {
        for key in [
            "error",
            "mu0_rel_err",
            "mu2_rel_err",
            "mu1_drift",
            "lost_volume_fraction",
            "wall_s",
            "rhs_evals",
            "steps",
        ] {
            assert!(r[key].is_number(), "{key} missing in {r}");
        }
        assert!(num(r, "mu1_drift").abs() < 1e-12, "{r}");
        assert!(num(r, "error") > 0.0 && num(r, "error") < 0.2, "{r}");
    }
    for kernel in ["constant", "sum", "shear"] {
        for aggregated in ["50 %", "95 %"] {
            let error = |ratio: f64| {
                let r = runs
                    .iter()
                    .find(|r| {
                        r["kernel"] == kernel
                            && r["aggregated"] == aggregated
                            && r["method"] == "cell-average"
                            && num(r, "rtol") == 1e-8
                            && (num(r, "ratio") - ratio).abs() < 1e-12
                    })
                    .unwrap();
                num(r, "error")
            };
            let (coarse, fine) = (error(2.0), error(2f64.powf(0.25)));
            assert!(
                fine < coarse / 3.0,
                "{kernel} {aggregated}: {coarse} → {fine}"
            );
        }
    }
    // the fast birth terms' crossover lines (FFT on 8 uniform grids,
    // prefix sums on 2 × 10 geometric ones): each agrees with the pair
    // table, and the prefix sums keep only a band of it
    let births: Vec<&serde_json::Value> = lines
        .iter()
        .filter(|l| l.get("birth_term").is_some())
        .collect();
    assert_eq!(births.len(), 28);
    for b in &births {
        assert!(
            num(b, "largest_difference_over_largest_rate") < 1e-12,
            "{b}"
        );
        assert!(num(b, "direct_us") > 0.0 && num(b, "fast_us") > 0.0, "{b}");
    }
    assert_eq!(births.iter().filter(|b| b["fast"] == "fft").count(), 8);
    for b in births.iter().filter(|b| b["fast"] == "prefix sums") {
        let (cells, pairs) = (num(b, "cells"), num(b, "fast_pairs"));
        assert_eq!(num(b, "direct_pairs"), cells * (cells + 1.0) / 2.0, "{b}");
        // a band of at most 14 partners a cell: on ⁴√2, x_k(1 + r^-d)
        // stays below cell k's upper edge √r x_k (cell average) from
        // d = 14 and below x_(k+1) (fixed pivot) from d = 10
        assert!(pairs <= 14.0 * cells, "{b}");
    }
    let chart = std::fs::read_to_string(dir.join("work-precision.svg")).unwrap();
    // drawn again from the saved lines: the same chart, whose narrow axes
    // are labelled at 2 and 5 × 10^k as well as at the powers of ten
    let jsonl = dir.join("work-precision.jsonl");
    std::fs::write(&jsonl, &out.stdout).unwrap();
    let again = dir.join("again");
    run(Command::new(bin("macro-pbe"))
        .args(["bench", "--chart-from"])
        .arg(&jsonl)
        .arg("--out")
        .arg(&again));
    let redrawn = std::fs::read_to_string(again.join("work-precision.svg")).unwrap();
    assert_eq!(
        redrawn, chart,
        "the chart from the JSON lines is the run's own"
    );
    assert!(
        chart.contains("\n2e-") && chart.contains("\n5e-"),
        "1-2-5 labels"
    );
    // lines that are not a study's are refused, naming the file
    std::fs::write(&jsonl, "{\"kernel\": \"sum\"}\n").unwrap();
    let o = Command::new(bin("macro-pbe"))
        .args(["bench", "--chart-from"])
        .arg(&jsonl)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("work-precision.jsonl: no work-precision runs"),
        "{err}"
    );
}

/// `micro-dpm bench --from`: a bench that starts from a run's checkpoint
/// times the developed bed. Here the mini bed run with checkpoints every
/// 0.1 s; the bench from its folder starts at the latest complete boundary
/// (0.5 s) with the bed as the run left it (particles merged), and its
/// collisions over 0.1 s are the run's own in its last window (the same
/// bed at the same time; the bench does not aggregate, the run does at
/// p = 0.01). A scene that is not the checkpoint's is
/// refused, naming the fix. `snapshot --from` draws from the same
/// checkpoint.
#[test]
fn a_bench_from_a_checkpoint_times_the_developed_bed() {
    use schemas::messages::StatsWindow;
    use schemas::reader::Recording;
    let dir = common::scratch("bench-from");
    let text = std::fs::read_to_string(repo().join("scenes/pseudo3d-mini.toml")).unwrap();
    let text = text.replace("window_s = 0.1", "window_s = 0.1\ncheckpoint_every_s = 0.1");
    let scene = dir.join("mini.toml");
    std::fs::write(&scene, text).unwrap();
    let out = dir.join("run");
    common::live(
        &scene,
        &out,
        &format!("e2e-bench-from-{}", std::process::id()),
    );
    let bench_from = |scene: &std::path::Path, from: &std::path::Path| {
        Command::new(bin("micro-dpm"))
            .arg("bench")
            .arg(scene)
            .arg("--from")
            .arg(from)
            .args(["--for", "0.1", "--json"])
            .output()
            .unwrap()
    };
    let o = bench_from(&out.join("scene.toml"), &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let b: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(num(&b, "from_s"), 0.5, "{b}");
    assert_eq!(num(&b, "sim_s"), 0.1, "{b}");
    let rec = Recording::open(&out.join("run.mcap")).unwrap();
    let stats: Vec<StatsWindow> = rec.payloads(schemas::topics::STATS).unwrap();
    let last = stats.last().unwrap();
    assert_eq!((last.t0_s, last.t1_s), (0.5, 0.6));
    let particles: u64 = last.counts_t0.iter().map(|c| c.count).sum();
    assert_eq!(
        num(&b, "particles"),
        particles as f64,
        "the bed the run left at 0.5 s"
    );
    assert!(particles < 1500, "the run merged some particles by 0.5 s");
    // the same 0.1 s of the same bed: the run's window and the bench
    // collide alike (measured 30 828 against 31 081: the run's merges at
    // p = 0.01 set the trajectories apart; from the packed start the first
    // 0.1 s give 28 216, and the first 0.05 s from 0.5 s alone 38 % more
    // a second than the whole window: a rate wants the whole window)
    let run_collisions = last.pairs.iter().map(|p| p.collisions).sum::<u64>() as f64;
    let bench_collisions = num(&b, "collisions");
    eprintln!(
        "collisions in 0.5–0.6 s: the run's window {run_collisions}, the bench from its checkpoint {bench_collisions}"
    );
    assert!(
        (bench_collisions / run_collisions - 1.0).abs() < 0.03,
        "bench {bench_collisions} against the run's {run_collisions}"
    );
    // the checkpoint of another scene's bed
    let o = bench_from(&repo().join("scenes/bed3d-mini.toml"), &out);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("the checkpoint's bed is not the one") && err.contains("scene.toml"),
        "{err}"
    );
    // `snapshot --from` draws the same bed at its checkpoint's time and
    // refuses a time before it, naming the flag
    let snapshot_from = |at: &str| {
        Command::new(bin("micro-dpm"))
            .arg("snapshot")
            .arg(out.join("scene.toml"))
            .arg("--from")
            .arg(&out)
            .args(["--at", at, "--out"])
            .arg(dir.join("pictures"))
            .output()
            .unwrap()
    };
    let o = snapshot_from("0.5,0.55");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let listed = String::from_utf8_lossy(&o.stdout);
    assert!(
        listed.contains("bed-t000.500s.png") && listed.contains("bed-t000.550s.png"),
        "{listed}"
    );
    let o = snapshot_from("0.3");
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--at 0.3") && err.contains("before the checkpoint's bed (t = 0.5 s)"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
