//! `coupler.micro_policy = "bursts"` through the live loop: the micro side
//! pauses once the estimates converge, runs again for a burst every
//! `burst_every_s` of macro time, keeps running after a burst the model
//! does not predict, and every decision is recorded with its reason; the
//! recording replays bit for bit.

use std::process::Command;

mod common;
use common::{bin, live, live_command, repo, run_ok, scratch};

use schemas::messages::{KernelUpdate, Lifecycle, LifecycleEvent, PsdSnapshot, StatsWindow};
use schemas::reader::Recording;
use schemas::scene::Scene;
use schemas::topics::{COUPLER_LIFECYCLE, KERNEL, PSD, STATS};

/// The coupler's verdicts on the micro side, in order.
fn decisions(rec: &Recording) -> Vec<Lifecycle> {
    rec.payloads::<Lifecycle>(COUPLER_LIFECYCLE)
        .unwrap()
        .into_iter()
        .filter(|l| {
            matches!(
                l.event,
                LifecycleEvent::MicroContinue
                    | LifecycleEvent::MicroPause
                    | LifecycleEvent::MicroStop
            )
        })
        .collect()
}

/// Every pause is answered by a burst for the same window once the macro
/// side is `every_s` further on; the last decision is the one stop.
fn assert_pauses_are_answered(d: &[Lifecycle]) {
    let stops: Vec<usize> = (0..d.len())
        .filter(|&i| d[i].event == LifecycleEvent::MicroStop)
        .collect();
    assert_eq!(stops, vec![d.len() - 1], "one stop, last");
    for (i, p) in d.iter().enumerate() {
        if p.event == LifecycleEvent::MicroPause {
            let next = &d[i + 1];
            assert_eq!(next.event, LifecycleEvent::MicroContinue);
            assert_eq!(next.sim_time_s, p.sim_time_s);
            assert!(next.reason.starts_with("burst: "), "{}", next.reason);
        }
    }
}

/// The well-mixed scene (η and K0 do not drift): the micro side pauses
/// at the first window the test allows, each burst is what the model
/// predicts, and the bed is paused, not re-seeded: its windows are the
/// full run's first ones, bit for bit.
#[test]
fn bursts_pause_and_run_again_on_the_well_mixed_scene() {
    let dir = scratch("bursts-well-mixed");
    let scene_path = repo().join("scenes/well-mixed.toml");
    let scene = Scene::from_file(&scene_path).unwrap();
    let windows = scene.windows() as usize;
    let pid = std::process::id();
    live(
        &scene_path,
        &dir.join("full"),
        &format!("bursts-full-{pid}"),
    );
    run_ok(
        live_command(&scene_path, &dir.join("bursts"), &format!("bursts-{pid}"))
            .args(["--micro-policy", "bursts"]),
    );
    let full = Recording::open(&dir.join("full")).unwrap();
    let rec = Recording::open(&dir.join("bursts")).unwrap();
    common::assert_gapless(&rec, "bursts");

    let d = decisions(&rec);
    assert_pauses_are_answered(&d);
    let pauses: Vec<f64> = d
        .iter()
        .filter(|l| l.event == LifecycleEvent::MicroPause)
        .map(|l| l.sim_time_s)
        .collect();
    // 7 s: four windows with aggregation (from 3 s) for K0; then bursts of
    // 2 windows (the default) every 5 s of macro time: 12, 17, 22 s, and
    // the stop when fewer than 5 s are left
    assert_eq!(pauses, vec![7.0, 9.0, 11.0, 13.0]);
    assert_eq!(d.last().unwrap().sim_time_s, 15.0);
    assert!(
        d.iter()
            .all(|l| !l.reason.contains("not what the model predicts"))
    );

    let stats: Vec<StatsWindow> = rec.payloads(STATS).unwrap();
    let stats_full: Vec<StatsWindow> = full.payloads(STATS).unwrap();
    assert_eq!(stats.len(), 15);
    for (a, b) in stats.iter().zip(&stats_full) {
        assert_eq!(
            a.without_clocks(),
            b.without_clocks(),
            "window {}",
            a.window
        );
    }

    // the macro side: measured updates in lockstep (to 7 s), then each
    // pause's model carried on for its 5 windows
    let kernel: Vec<KernelUpdate> = rec.payloads(KERNEL).unwrap();
    let kernel_full: Vec<KernelUpdate> = full.payloads(KERNEL).unwrap();
    assert_eq!(kernel.len(), windows);
    for (a, b) in kernel[..7].iter().zip(&kernel_full) {
        assert_eq!(a, b, "window {}", a.window);
    }
    for (k, u) in kernel.iter().enumerate().skip(7) {
        assert!(u.extrapolated && u.window as usize == k);
        let block_start = 7 + (k - 7) / 5 * 5;
        assert_eq!(u.eta_per_s, kernel[block_start].eta_per_s, "window {k}");
    }
    // the four models fed after the four pauses differ: the bursts were fitted
    let fed: Vec<f64> = [7, 12, 17, 22]
        .iter()
        .map(|&k| kernel[k].eta_per_s)
        .collect();
    assert!(fed.windows(2).all(|p| p[0] != p[1]), "{fed:?}");
    assert_eq!(rec.payloads::<PsdSnapshot>(PSD).unwrap().len(), windows);

    // the chart names the policy with its settings
    run_ok(
        Command::new(bin("coupler"))
            .arg("policies")
            .arg(dir.join("full"))
            .arg(dir.join("bursts"))
            .args(["--at", "10,20,30", "--out"])
            .arg(dir.join("policies")),
    );
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("policies/policies.json")).unwrap())
            .unwrap();
    assert_eq!(rows[1]["label"], "bursts ±10 %, 2 windows every 5 s");
    assert_eq!(rows[1]["micro_stopped_at_s"], 15.0);

    common::assert_replays_bit_for_bit(&dir.join("bursts"));
    // no checkpoint boundary is left that could not complete
    common::assert_only_complete_boundaries(&dir.join("bursts"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The mini bed, aggregating from 0.2 s, ±50 %, a burst of one window
/// every 0.3 s: its η and K0 still move after the start-up, so the
/// recording holds a pause, bursts, a burst the model does not predict
/// (the micro side then runs on) and the stop, each with its reason, and
/// replays bit for bit.
#[test]
#[ignore = "slow: ~16 s, the mini bed under bursts"]
fn a_bed_under_bursts_pauses_runs_on_after_a_drift_and_stops() {
    let dir = scratch("bursts-bed");
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(repo().join("scenes/pseudo3d-mini.toml"))
        .unwrap()
        .replace("end_s = 0.6", "end_s = 1.6")
        .replace("aggregation_from_s = 0.3", "aggregation_from_s = 0.2")
        + "\n[coupler]\nmicro_policy = \"bursts\"\nconverged_within = 0.5\nburst_every_s = 0.3\nburst_windows = 1\n";
    let scene_path = dir.join("mini-bursts.toml");
    std::fs::write(&scene_path, text).unwrap();
    let scene = Scene::from_file(&scene_path).unwrap();
    run_ok(&mut live_command(
        &scene_path,
        &dir.join("run"),
        &format!("bursts-bed-{}", std::process::id()),
    ));
    let rec = Recording::open(&dir.join("run")).unwrap();
    common::assert_gapless(&rec, "bursts, bed");
    let d = decisions(&rec);
    assert_pauses_are_answered(&d);
    let says = |what: &str| d.iter().filter(|l| l.reason.contains(what)).count();
    assert!(d.iter().any(|l| l.event == LifecycleEvent::MicroPause));
    assert!(says("burst: the macro side has reached") >= 1);
    assert!(says("the block is what the model predicts") >= 1);
    assert!(
        says("the block is not what the model predicts") >= 1,
        "{d:#?}"
    );
    // one decision per window the micro side sent, plus one per burst
    let stats: Vec<StatsWindow> = rec.payloads(STATS).unwrap();
    let bursts = says("burst: the macro side has reached");
    assert_eq!(d.len(), stats.len() + bursts);
    for (k, w) in stats.iter().enumerate() {
        assert_eq!(w.window as usize, k, "the bed's windows follow each other");
    }
    assert!(stats.len() < scene.windows() as usize);
    assert_eq!(
        rec.payloads::<PsdSnapshot>(PSD).unwrap().len(),
        scene.windows() as usize
    );
    common::assert_replays_bit_for_bit(&dir.join("run"));
    let _ = std::fs::remove_dir_all(&dir);
}
