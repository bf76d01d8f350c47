//! `coupler.micro_policy = "until-converged"` through the live loop: the
//! micro side stops once the coupler's estimates are within the
//! tolerance, every verdict is recorded, the macro side goes on alone to
//! the scene's end, and the recording replays bit for bit.

use std::process::Command;

mod common;
use common::{bin, live, live_command, repo, run_ok, scratch};

use schemas::messages::{KernelUpdate, LifecycleEvent, PsdSnapshot, StatsWindow};
use schemas::reader::Recording;
use schemas::scene::Scene;
use schemas::topics::{COUPLER_LIFECYCLE, KERNEL, PSD, STATS};

/// The tolerance of the test: ±10 % on every interval.
const WITHIN: f64 = 0.1;

/// The well-mixed scene (its kernel does not drift, its truth is known):
/// run in full, and under `until-converged` from the command line.
#[test]
fn until_converged_stops_the_micro_side_early_and_the_pbe_still_follows() {
    let dir = scratch("until-converged");
    let scene_path = repo().join("scenes/well-mixed.toml");
    let scene = Scene::from_file(&scene_path).unwrap();
    let windows = scene.windows() as usize;
    let pid = std::process::id();
    live(
        &scene_path,
        &dir.join("full"),
        &format!("policy-full-{pid}"),
    );
    run_ok(
        live_command(
            &scene_path,
            &dir.join("adaptive"),
            &format!("policy-ad-{pid}"),
        )
        .args(["--micro-policy", "until-converged"])
        .args(["--converged-within", &WITHIN.to_string()]),
    );
    let full = Recording::open(&dir.join("full")).unwrap();
    let ad = Recording::open(&dir.join("adaptive")).unwrap();
    common::assert_gapless(&ad, "until-converged");

    // the run's folder and recording say what the run did
    let written = std::fs::read_to_string(dir.join("adaptive/scene.toml")).unwrap();
    let written = Scene::from_toml("scene.toml", &written).unwrap();
    assert_eq!(
        written.coupler.micro_policy,
        schemas::scene::MicroPolicy::UntilConverged
    );
    assert_eq!(written.coupler.converged_within, WITHIN);

    // the micro side stopped early, after the same windows as the full run
    let stats_full: Vec<StatsWindow> = full.payloads(STATS).unwrap();
    let stats: Vec<StatsWindow> = ad.payloads(STATS).unwrap();
    let n = stats.len();
    assert_eq!(stats_full.len(), windows);
    assert!(
        n >= 7 && n < windows,
        "stopped after {n} of {windows} windows (η needs 3, K0 4 from 3 s)"
    );
    for (a, b) in stats.iter().zip(&stats_full) {
        assert_eq!(
            a.without_clocks(),
            b.without_clocks(),
            "window {}",
            a.window
        );
    }

    // one verdict per window the micro side sent: go on, …, go on, stop
    let verdicts: Vec<_> = ad
        .payloads(COUPLER_LIFECYCLE)
        .unwrap()
        .into_iter()
        .filter(|l| {
            matches!(
                l.event,
                LifecycleEvent::MicroContinue | LifecycleEvent::MicroStop
            )
        })
        .collect();
    assert_eq!(verdicts.len(), n);
    for (v, w) in verdicts.iter().zip(&stats) {
        assert_eq!(v.sim_time_s, w.t1_s);
        assert!(v.reason.contains("η"), "{}", v.reason);
    }
    assert!(
        verdicts[..n - 1]
            .iter()
            .all(|v| v.event == LifecycleEvent::MicroContinue)
    );
    let stop = &verdicts[n - 1];
    assert_eq!(stop.event, LifecycleEvent::MicroStop);
    assert!(stop.reason.contains("K0"), "{}", stop.reason);

    // the kernel: measured as in the full run up to the stop, then the last
    // one carried on to every later window
    let kernel: Vec<KernelUpdate> = ad.payloads(KERNEL).unwrap();
    let kernel_full: Vec<KernelUpdate> = full.payloads(KERNEL).unwrap();
    assert_eq!(kernel.len(), windows);
    for (a, b) in kernel[..n].iter().zip(&kernel_full) {
        assert_eq!(a, b, "window {}", a.window);
    }
    let last = &kernel[n - 1];
    for (k, u) in kernel.iter().enumerate().skip(n) {
        assert!(u.extrapolated);
        assert_eq!(u.window as usize, k);
        assert_eq!(u.t1_s, scene.window_start_s(k as u32 + 1));
        assert_eq!((u.eta_per_s, u.k0), (last.eta_per_s, last.k0));
    }
    // the converged estimates: within the tolerance and covering the truth
    let wm = scene.well_mixed.as_ref().unwrap();
    let half = |i: schemas::messages::Interval| (i.hi - i.lo) / (i.hi + i.lo);
    assert!(half(last.eta_batch_ci95) <= WITHIN);
    assert!(half(last.k0_ci95) <= WITHIN);
    // (the exact Poisson interval: the well-mixed collisions are Poisson)
    assert!(
        last.eta_ci95.contains(wm.eta_true_per_s),
        "{:?}",
        last.eta_ci95
    );
    assert!(
        last.k0_ci95.contains(wm.success_probability),
        "{:?}",
        last.k0_ci95
    );

    // the macro side went on to the end; its particle number there
    // against the full run's exact process: its aggregations A are off by
    // at most the estimates' error (each within ±10 %, so ±2·10 % of A in
    // the kernel ηK0) plus the exact process's own noise (3√A)
    let psd: Vec<PsdSnapshot> = ad.payloads(PSD).unwrap();
    assert_eq!(psd.len(), windows);
    let n0: u64 = scene.particles.initial_counts.iter().sum();
    let micro_end = common::particles_at_end(&stats_full);
    let a = (n0 - micro_end) as f64;
    let pbe_end = psd.last().unwrap().mu0;
    assert!(
        (pbe_end - micro_end as f64).abs() <= 2.0 * WITHIN * a + 3.0 * a.sqrt(),
        "PBE {pbe_end} against the exact process {micro_end} after {a} aggregations"
    );

    // the chart: the full run first, its own PBE against its own DPM as
    // the live coupler compared them; the adaptive run's micro side cheaper
    let charts = dir.join("policies");
    run_ok(
        Command::new(bin("coupler"))
            .arg("policies")
            .arg(dir.join("full"))
            .arg(dir.join("adaptive"))
            .args(["--at", "10,20,30", "--out"])
            .arg(&charts),
    );
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(charts.join("policies.json")).unwrap())
            .unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 2);
    assert_eq!(rows[0]["label"], "full");
    assert!(rows[0]["micro_stopped_at_s"].is_null());
    assert_eq!(rows[1]["label"], "until-converged ±10 %");
    assert_eq!(rows[1]["micro_stopped_at_s"], stats[n - 1].t1_s);
    // the cost axis is the events the micro side simulated, its windows'
    // summed: the adaptive run's strictly fewer (it stopped), each run's
    // exactly its recording's
    let events = |r: &serde_json::Value| r["micro_events"].as_u64().unwrap();
    let sum = |w: &[StatsWindow]| w.iter().map(|w| w.events).sum::<u64>();
    assert_eq!(events(&rows[0]), sum(&stats_full), "{rows:?}");
    assert_eq!(events(&rows[1]), sum(&stats), "{rows:?}");
    assert!(0 < events(&rows[1]) && events(&rows[1]) < events(&rows[0]));
    // CPU time is carried by every window (in the table, not on the axis)
    let cpu = |r: &serde_json::Value| r["micro_cpu_s"].as_f64().unwrap();
    let cpu_windows: f64 = stats.iter().map(|w| w.cpu_s).sum();
    assert!(
        0.0 < cpu(&rows[1]) && (cpu(&rows[1]) - cpu_windows).abs() <= 1e-9 * cpu_windows,
        "{rows:?}"
    );
    let recorded: Vec<schemas::messages::Comparison> =
        full.payloads(schemas::topics::COMPARISON).unwrap();
    for e in rows[0]["errors"].as_array().unwrap() {
        let t = e["t_s"].as_f64().unwrap();
        let c = recorded.iter().find(|c| c.t_s == t).unwrap();
        assert_eq!(e["l1_over_poisson"].as_f64().unwrap(), c.l1_over_poisson);
        assert_eq!(e["rel_diff_mu2"].as_f64().unwrap(), c.rel_diff_mu2);
    }
    let svg = std::fs::read_to_string(charts.join("policies.svg")).unwrap();
    assert!(svg.contains("<circle") && svg.contains("until-converged"));
    assert!(svg.contains("events the micro side simulated"));

    // replay alone reproduces it
    common::assert_replays_bit_for_bit(&dir.join("adaptive"));
    common::assert_report_renders(&dir.join("adaptive"), &dir.join("report"));
    // the report shows the macro side alone at a time after the stop
    run_ok(
        Command::new(bin("coupler"))
            .arg("report")
            .arg(dir.join("adaptive"))
            .args(["--at", "20", "--out"])
            .arg(dir.join("report-at")),
    );
    let svg = std::fs::read_to_string(dir.join("report-at/distributions.svg")).unwrap();
    assert!(
        svg.contains("t = 20 s: macro (line; the micro side had stopped)"),
        "no macro-only distribution at 20 s"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A policy the program does not know, and a tolerance out of range,
/// are refused before anything runs, naming the flag or key.
#[test]
fn a_bad_policy_or_tolerance_is_refused() {
    let dir = scratch("bad-policy");
    let scene = repo().join("scenes/quickstart.toml");
    for (args, says) in [
        (
            vec!["--micro-policy", "sometimes"],
            "--micro-policy sometimes",
        ),
        (vec!["--converged-within", "1.5"], "converged_within"),
    ] {
        let out = Command::new(bin("coupler"))
            .arg("live")
            .arg(&scene)
            .arg("--out")
            .arg(dir.join("out"))
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(says),
            "{args:?}: {err}"
        );
        assert!(!dir.join("out/run.mcap").exists());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The three-terminal start under `until-converged`, the policy in the
/// scene file all three read: micro-dpm started by hand stops when the
/// coupler says so and exits cleanly, macro-pbe goes on to the end, and
/// the recording replays bit for bit.
#[test]
fn until_converged_works_with_peers_started_by_hand() {
    let dir = scratch("until-converged-attach");
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(repo().join("scenes/well-mixed.toml")).unwrap()
        + "\n[coupler]\nmicro_policy = \"until-converged\"\n";
    let scene_path = dir.join("well-mixed-until-converged.toml");
    std::fs::write(&scene_path, text).unwrap();
    let windows = Scene::from_file(&scene_path).unwrap().windows() as usize;
    let run_id = format!("policy-attach-{}", std::process::id());
    let peers = common::start_peers(&scene_path, &run_id);
    std::thread::sleep(std::time::Duration::from_millis(300));
    run_ok(
        Command::new(bin("coupler"))
            .arg("live")
            .arg(&scene_path)
            .args(["--attach", "--run-id", &run_id, "--quiet", "--out"])
            .arg(dir.join("run")),
    );
    for p in peers {
        let out = p.wait_with_output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let rec = Recording::open(&dir.join("run")).unwrap();
    common::assert_gapless(&rec, "until-converged, three terminals");
    let stops = rec
        .payloads(COUPLER_LIFECYCLE)
        .unwrap()
        .into_iter()
        .filter(|l| l.event == LifecycleEvent::MicroStop)
        .count();
    assert_eq!(stops, 1);
    let n = rec.payloads::<StatsWindow>(STATS).unwrap().len();
    assert!(n < windows, "the micro side ran {n} of {windows} windows");
    assert_eq!(rec.payloads::<PsdSnapshot>(PSD).unwrap().len(), windows);
    common::assert_replays_bit_for_bit(&dir.join("run"));
    let _ = std::fs::remove_dir_all(&dir);
}
