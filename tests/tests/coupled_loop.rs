//! End to end: the three real processes over iceoryx2, the recording they
//! leave, and the PBE replayed alone from it.
//!
//! The binaries must be built in the same profile first; the README's test
//! command (`cargo build --release --workspace --bins && cargo test --release --workspace`)
//! does that.

use std::process::Command;

mod common;
use common::{bin, live, repo, run_ok as run, scratch};

use schemas::messages::{PsdSnapshot, StatsWindow};
use schemas::reader::Recording;
use schemas::scene::Scene;
use schemas::topics::{KERNEL, PSD, RUN, STATS};

#[test]
fn live_run_records_everything_and_replays_bit_for_bit() {
    let dir = scratch("live");
    let scene_path = repo().join("scenes/quickstart.toml");
    let scene = Scene::from_file(&scene_path).unwrap();
    live(&scene_path, &dir, &format!("e2e-{}", std::process::id()));
    let mcap = dir.join("run.mcap");

    // an independent reader: Python mcap + jsonschema
    let py = run(Command::new("python3")
        .arg(repo().join("tests/py/check_mcap.py"))
        .arg(&mcap));
    let summary: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    let windows = scene.windows() as u64;
    assert_eq!(summary["channels"]["/micro/stats"], windows);
    assert_eq!(summary["channels"]["/coupler/kernel"], windows);
    assert_eq!(summary["channels"]["/macro/psd"], windows);
    // Foxglove's native channels: a collision grid per window, and a log line per lifecycle event
    assert_eq!(summary["channels"]["/foxglove/collisions"], windows);
    assert!(summary["channels"]["/foxglove/log"].as_u64().unwrap() >= 6);
    assert_eq!(
        summary["finished"],
        serde_json::json!(["coupler", "macro-pbe", "micro-dpm"])
    );

    // `coupler info`: each channel with the independent reader's count,
    // its time span and schema, then the run's metadata, each key once
    let info = run(Command::new(bin("coupler")).arg("info").arg(&dir));
    let info = String::from_utf8_lossy(&info.stdout);
    for (channel, n) in summary["channels"].as_object().unwrap() {
        let line = info
            .lines()
            .find(|l| l.split_whitespace().next() == Some(channel.as_str()))
            .unwrap_or_else(|| panic!("{channel} missing from info:\n{info}"));
        let cols: Vec<&str> = line.split_whitespace().collect();
        assert_eq!(cols[1], n.to_string(), "{line}");
    }
    let stats_line = info
        .lines()
        .find(|l| l.starts_with("/micro/stats"))
        .unwrap();
    let cols: Vec<&str> = stats_line.split_whitespace().collect();
    assert_eq!(
        &cols[2..],
        ["0.500", "6.000", "fbagg.StatsWindow"],
        "{stats_line}"
    );
    for key in [
        "run_id",
        "scene_name: quickstart",
        "seed: ",
        "coupler_version",
        "wall_s",
    ] {
        assert_eq!(
            info.lines().filter(|l| l.starts_with(key)).count(),
            1,
            "{key} in\n{info}"
        );
    }
    assert!(info.contains("attachments: scene.toml"), "{info}");

    // the Rust reader: every channel gapless, every message typed
    let rec = Recording::open(&mcap).unwrap();
    common::assert_gapless(&rec, "live run");
    let stats: Vec<StatsWindow> = rec.payloads(STATS).unwrap();
    assert_eq!(rec.messages(RUN).unwrap().len(), 1);
    // log_time is simulation time: each window's message at its t1
    for (h, w) in rec.messages(STATS).unwrap() {
        assert_eq!(h.log_time_ns, schemas::sim_time_ns(w.t1_s));
    }
    assert!(
        stats.iter().map(|w| w.merges.len()).sum::<usize>() > 100,
        "the scene must aggregate"
    );

    // the estimates cover the truth
    let wm = scene.well_mixed.as_ref().unwrap();
    let last = rec.messages(KERNEL).unwrap().pop().unwrap().1;
    assert!(
        last.eta_ci95.contains(wm.eta_true_per_s),
        "η_true = {} outside {:?}",
        wm.eta_true_per_s,
        last.eta_ci95
    );
    assert!(
        last.k0_ci95.contains(wm.success_probability),
        "p_true = {} outside {:?} (K0 = {:?})",
        wm.success_probability,
        last.k0_ci95,
        last.k0
    );
    assert!(
        last.eta_ci95.hi - last.eta_ci95.lo < 0.05 * wm.eta_true_per_s,
        "{:?}",
        last.eta_ci95
    );

    // the macro side followed the micro side: number within 5 % at the end
    assert_macro_number_follows(&rec, &stats);

    // replay: the PBE alone reproduces the live snapshots bit for bit
    common::assert_replays_bit_for_bit(&mcap);

    // the report renders: a page and six figures with real content
    common::assert_report_renders(&mcap, &dir.join("report"));
    // beside what was measured, what the scene set
    let html = std::fs::read_to_string(dir.join("report/index.html")).unwrap();
    let truth = scene.well_mixed.as_ref().unwrap();
    assert!(
        html.contains(&format!(
            "η = {} 1/s (eta_true_per_s), K0 = p = {} (success_probability)",
            truth.eta_true_per_s, truth.success_probability
        )),
        "the report does not show the scene's η and p"
    );
    // merges of the well-mixed scene succeed with one probability whatever
    // their size: the efficiency by merged size is flat, its α interval
    // holds 0 (this seed's run; the interval is 95 %)
    let law = html
        .split_once("α = ")
        .and_then(|(_, rest)| rest.split_once(", 95 % ["))
        .map(|(_, rest)| rest)
        .and_then(|rest| rest.split_once("zzz-never").map_or(Some(("", rest)), Some))
        .and_then(|(_, rest)| rest.split_once(']'))
        .map(|(inside, _)| inside.to_owned())
        .expect("the report's efficiency by merged size");
    let (lo, hi) = law.split_once(", ").unwrap();
    let (lo, hi): (f64, f64) = (lo.parse().unwrap(), hi.parse().unwrap());
    assert!(lo <= 0.0 && 0.0 <= hi, "α 95 % [{lo}, {hi}] excludes 0");
    assert!(hi - lo < 1.0, "α 95 % [{lo}, {hi}] says nothing");
    // and the η chart draws it, the heat maps have their colour scale
    let eta_svg = std::fs::read_to_string(dir.join("report/eta.svg")).unwrap();
    assert!(
        eta_svg.contains(&format!("true η = {} 1/s", truth.eta_true_per_s)),
        "the η chart does not draw the scene's η"
    );
    let surface = std::fs::read_to_string(dir.join("report/collision-surface.svg")).unwrap();
    assert!(
        surface.lines().any(|l| l.trim() == "m³/s (log)"),
        "no colour scale on the heat maps (labelled logarithmic)"
    );
    // --at adds the distributions at chosen times (the nearest window ends)
    let t_mid = stats[stats.len() / 2].t1_s;
    run(Command::new(bin("coupler"))
        .arg("report")
        .arg(&mcap)
        .arg("--at")
        .arg(format!("{}", t_mid - 0.01))
        .arg("--out")
        .arg(dir.join("report-at")));
    let svg = std::fs::read_to_string(dir.join("report-at/distributions.svg")).unwrap();
    assert!(
        svg.contains(&format!("t = {t_mid} s: micro")),
        "no distribution at {t_mid} s"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn two_runs_at_once_never_see_each_other() {
    let a_dir = scratch("a");
    let b_dir = scratch("b");
    let base = std::fs::read_to_string(repo().join("scenes/quickstart.toml")).unwrap();
    let a_scene = a_dir.join("a.toml");
    let b_scene = b_dir.join("b.toml");
    std::fs::write(&a_scene, base.replace("seed = 20261212", "seed = 1")).unwrap();
    std::fs::write(
        &b_scene,
        base.replace("seed = 20261212", "seed = 2")
            .replace("end_s = 6.0", "end_s = 4.0"),
    )
    .unwrap();
    let pid = std::process::id();
    let (a_id, b_id) = (format!("twin-a-{pid}"), format!("twin-b-{pid}"));
    let (a, b) = std::thread::scope(|s| {
        let a = s.spawn(|| live(&a_scene, &a_dir.join("out"), &a_id));
        let b = s.spawn(|| live(&b_scene, &b_dir.join("out"), &b_id));
        (a.join().unwrap(), b.join().unwrap())
    });
    assert!(a.status.success() && b.status.success());
    for (dir, id, seed, windows) in [(&a_dir, &a_id, 1, 12), (&b_dir, &b_id, 2, 8)] {
        let rec = Recording::open(&dir.join("out/run.mcap")).unwrap();
        let runs = rec.messages(RUN).unwrap();
        assert_eq!(runs.len(), 1);
        assert_eq!(&runs[0].1.run_id, id);
        assert_eq!(runs[0].1.seed, seed);
        assert_eq!(rec.messages(STATS).unwrap().len(), windows);
    }
    // `coupler compare` of the two seeds: its largest relative differences
    // of μ0 and μ2 over the 8 times both have, against the same computed
    // here from the recorded numbers and pivots (printed to 4 digits)
    let (a_mcap, b_mcap) = (a_dir.join("out/run.mcap"), b_dir.join("out/run.mcap"));
    let out = run(Command::new(bin("coupler"))
        .arg("compare")
        .arg(&a_mcap)
        .arg(&b_mcap)
        .arg("--out")
        .arg(a_dir.join("compare")));
    let text = String::from_utf8_lossy(&out.stdout);
    let psd = |path: &std::path::Path| -> Vec<PsdSnapshot> {
        Recording::open(path).unwrap().payloads(PSD).unwrap()
    };
    let (pa, pb) = (psd(&a_mcap), psd(&b_mcap));
    let moment = |s: &PsdSnapshot, p: i32| -> f64 {
        s.numbers
            .iter()
            .zip(&s.pivots_m3)
            .map(|(n, x)| n * x.powi(p))
            .sum()
    };
    let largest = |p: i32| {
        pb.iter()
            .map(|b| {
                let a = pa.iter().find(|a| (a.t_s - b.t_s).abs() < 1e-9).unwrap();
                (moment(b, p) / moment(a, p) - 1.0).abs()
            })
            .fold(0.0, f64::max)
    };
    let (d0, d2) = (largest(0), largest(2));
    assert!(d0 > 1e-3 && d2 > 1e-3, "two seeds differ: {d0}, {d2}");
    let summary = text
        .lines()
        .find(|l| l.starts_with("largest relative difference over 8 snapshots"))
        .unwrap_or_else(|| panic!("{text}"));
    let printed = |name: &str| -> f64 {
        let at = summary.find(&format!("{name} ")).unwrap() + name.len() + 1;
        summary[at..]
            .split([',', ' '])
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    for (name, ours) in [("mu0", d0), ("mu2", d2)] {
        let theirs = printed(name);
        assert!(
            (theirs / ours - 1.0).abs() < 1e-3,
            "{name}: printed {theirs}, recomputed {ours}: {summary}"
        );
    }
    let svg = std::fs::read_to_string(a_dir.join("compare/compare.svg")).unwrap();
    assert!(svg.len() > 5000 && svg.contains("<polyline") && svg.contains("B/A − 1"));
    let _ = std::fs::remove_dir_all(&a_dir);
    let _ = std::fs::remove_dir_all(&b_dir);
}

/// The three-terminal way: micro-dpm and macro-pbe started by hand first,
/// the coupler attaching to them.
#[test]
fn attach_to_processes_started_by_hand() {
    let dir = scratch("attach");
    let scene = repo().join("scenes/quickstart.toml");
    let run_id = format!("attach-{}", std::process::id());
    let peers = common::start_peers(&scene, &run_id);
    std::thread::sleep(std::time::Duration::from_millis(300));
    run(Command::new(bin("coupler"))
        .arg("live")
        .arg(&scene)
        .arg("--attach")
        .arg("--run-id")
        .arg(&run_id)
        .arg("--out")
        .arg(&dir)
        .arg("--quiet"));
    for (p, name) in peers.into_iter().zip(["macro-pbe", "micro-dpm"]) {
        let out = p.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{err}");
        // started by hand, each says what it waits for and what it did
        assert!(
            err.contains(&format!(
                "{name}: scene quickstart (run id {run_id}): waiting for the coupler"
            )),
            "{err}"
        );
        let done = if name == "micro-dpm" {
            "micro-dpm: finished: 12 windows to t = 6 s in "
        } else {
            "macro-pbe: finished: 12 kernel updates to t = 6 s ("
        };
        assert!(err.contains(done), "{err}");
    }
    let py = run(Command::new("python3")
        .arg(repo().join("tests/py/check_mcap.py"))
        .arg(dir.join("run.mcap")));
    let summary: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    assert_eq!(
        summary["finished"],
        serde_json::json!(["coupler", "macro-pbe", "micro-dpm"])
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Three terminals with two scenes: the peers started with the
/// quickstart scene, the coupler with a copy that differs by one comment.
/// The coupler refuses them by name, all three exit with an error, none
/// hangs; and the policy flags, which the peers could not see, are
/// refused with `--attach`.
#[test]
fn attach_refuses_peers_started_with_another_scene() {
    let dir = scratch("attach-mismatch");
    let scene = repo().join("scenes/quickstart.toml");
    let other = dir.join("quickstart-edited.toml");
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(&scene).unwrap() + "\n# edited\n";
    std::fs::write(&other, text).unwrap();
    let run_id = format!("attach-mismatch-{}", std::process::id());
    let peers = common::start_peers(&scene, &run_id);
    std::thread::sleep(std::time::Duration::from_millis(300));
    let mut coupler = Command::new(bin("coupler"));
    coupler
        .arg("live")
        .arg(&other)
        .arg("--attach")
        .arg("--run-id")
        .arg(&run_id)
        .arg("--out")
        .arg(dir.join("run"))
        .arg("--quiet");
    let out = coupler.output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("was started with another scene than the coupler's")
            && err.contains("same scene file"),
        "{err}"
    );
    for p in peers {
        let out = p.wait_with_output().unwrap();
        assert!(!out.status.success(), "a peer of a refused run must fail");
    }
    let out = Command::new(bin("coupler"))
        .arg("live")
        .arg(&scene)
        .args([
            "--attach",
            "--run-id",
            "x",
            "--micro-policy",
            "until-converged",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("cannot go with --attach") && err.contains("[coupler]"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `coupler.k0_size = "power-law"`: the kernel updates carry the fitted
/// size exponent (the well-mixed scene's merges have one probability at
/// every size: its α scatters about 0, from −0.56 over the first window's
/// few merges to −0.13 at the end), the PBE integrates with it and a
/// replay gives the live snapshots bit for bit; the last α fed is the
/// report's; the PBE's particle number follows the micro side's.
#[test]
fn a_size_law_feed_is_recorded_and_replays_bit_for_bit() {
    let dir = scratch("size-law");
    let scene_path = dir.join("sized.toml");
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(repo().join("scenes/quickstart.toml")).unwrap()
        + "\n[coupler]\nk0_size = \"power-law\"\n";
    std::fs::write(&scene_path, text).unwrap();
    live(
        &scene_path,
        &dir.join("out"),
        &format!("e2e-sized-{}", std::process::id()),
    );
    let mcap = dir.join("out/run.mcap");
    let rec = Recording::open(&mcap).unwrap();
    let kernels: Vec<schemas::messages::KernelUpdate> = rec.payloads(KERNEL).unwrap();
    let fed: Vec<f64> = kernels
        .iter()
        .filter(|k| k.aggregations > 0)
        .map(|k| k.k0_size_exponent)
        .collect();
    assert!(!fed.is_empty(), "no window with merges");
    // every merge has one probability here, so the true α is 0: the fits
    // scatter about it (the first windows' few merges most), and the last,
    // over all the run's merges, lies near it (measured −0.13)
    assert!(
        fed.iter()
            .all(|a| a.is_finite() && *a != 0.0 && a.abs() < 1.0),
        "α fed: {fed:?}"
    );
    assert!(fed.last().unwrap().abs() < 0.3, "α fed: {fed:?}");
    common::assert_replays_bit_for_bit(&mcap);
    // the last α fed is the report's fit of the same merges and collisions
    common::assert_report_renders(&mcap, &dir.join("report"));
    let html = std::fs::read_to_string(dir.join("report/index.html")).unwrap();
    let last = fed.last().unwrap();
    assert!(
        html.contains(&format!("<sup>−α</sup>, α = {last:.2}, 95 % [")),
        "the report's α is not the last one fed, {last:.2}"
    );
    let stats: Vec<StatsWindow> = rec.payloads(STATS).unwrap();
    assert_macro_number_follows(&rec, &stats);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `coupler.k0_size = "per-pair"`: after merges the updates carry each
/// class pair's efficiency over the size law (every factor finite and
/// positive), the PBE integrates with them (its numbers are not the size
/// law's alone) and a replay gives the live snapshots bit for bit.
/// `"auto"`: each window feeds what its log line names, exactly as that
/// feed's own run fed it (the same counts), with every candidate's AICc;
/// the quickstart's merges have one probability for every pair, so by
/// the end no per-pair efficiency is needed. `coupler refeed` of the
/// constant run under each of these feeds is each live run, bit for bit.
#[test]
fn per_pair_and_auto_efficiencies_are_fed_as_named_and_replay() {
    let dir = scratch("per-pair");
    std::fs::create_dir_all(&dir).unwrap();
    let base = std::fs::read_to_string(repo().join("scenes/quickstart.toml")).unwrap();
    let run = |size: &str| -> Vec<schemas::messages::KernelUpdate> {
        let scene = dir.join(format!("{size}.toml"));
        std::fs::write(&scene, format!("{base}\n[coupler]\nk0_size = \"{size}\"\n")).unwrap();
        live(
            &scene,
            &dir.join(size),
            &format!("e2e-k0-{size}-{}", std::process::id()),
        );
        Recording::open(&dir.join(size).join("run.mcap"))
            .unwrap()
            .payloads(KERNEL)
            .unwrap()
    };
    let per_pair = run("per-pair");
    let with_factors: Vec<_> = per_pair
        .iter()
        .filter(|k| !k.pair_efficiency.is_empty())
        .collect();
    assert!(!with_factors.is_empty(), "no window fed per-pair factors");
    for k in &with_factors {
        assert!(k.k0_size_exponent != 0.0, "window {}", k.window);
        assert!(
            k.pair_efficiency
                .iter()
                .all(|p| p.factor.is_finite() && p.factor > 0.0 && p.i <= p.j),
            "window {}: {:?}",
            k.window,
            k.pair_efficiency
        );
    }
    let power_law = run("power-law");
    assert_ne!(
        last_psd(&dir.join("per-pair")).numbers,
        last_psd(&dir.join("power-law")).numbers,
        "the per-pair factors were not integrated"
    );
    common::assert_replays_bit_for_bit(&dir.join("per-pair/run.mcap"));
    let rec = Recording::open(&dir.join("per-pair/run.mcap")).unwrap();
    let stats: Vec<StatsWindow> = rec.payloads(STATS).unwrap();
    assert_macro_number_follows(&rec, &stats);

    let constant = run("constant");
    let auto = run("auto");
    let lines: Vec<String> = Recording::open(&dir.join("auto/run.mcap"))
        .unwrap()
        .payloads(schemas::topics::LOG)
        .unwrap()
        .into_iter()
        .map(|l| l.message)
        .filter(|m| m.contains("): efficiency "))
        .collect();
    assert_eq!(lines.len(), auto.len(), "one line a window: {lines:?}");
    for (k, (a, line)) in auto.iter().zip(&lines).enumerate() {
        assert!(line.starts_with(&format!("window {} ", a.window)), "{line}");
        let fed = line.split("): efficiency ").nth(1).unwrap_or_default();
        let named = if fed.starts_with("per-pair") {
            &per_pair[k]
        } else if fed.starts_with("power-law") {
            &power_law[k]
        } else {
            assert!(fed.starts_with("constant"), "{line}");
            &constant[k]
        };
        assert_eq!(a, named, "{line}");
        assert!(
            !fed.contains("AICc") || (fed.contains("constant ") && fed.contains("merged-size ")),
            "{line}"
        );
    }
    assert!(
        !lines.last().unwrap().contains("efficiency per-pair"),
        "{lines:?}"
    );
    common::assert_replays_bit_for_bit(&dir.join("auto/run.mcap"));

    // `coupler refeed` of the constant run gives, feed for feed, what the
    // live runs of those settings fed and integrated: every window's PBE
    // μ0 and μ2 and its distance from the DPM to the last bit
    let refed = dir.join("refeed");
    common::run_ok(
        Command::new(bin("coupler"))
            .arg("refeed")
            .arg(dir.join("constant"))
            .args(["--feed", "shear:constant", "--feed", "shear:power-law"])
            .args(["--feed", "shear:per-pair", "--feed", "shear:auto"])
            .args(["--at", "6", "--out"])
            .arg(&refed),
    );
    let all: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(refed.join("refeed.json")).unwrap()).unwrap();
    let rows = all["feeds"].as_array().unwrap();
    assert_eq!(rows.len(), 4);
    for (row, live_run) in rows
        .iter()
        .zip(["constant", "power-law", "per-pair", "auto"])
    {
        let rec = Recording::open(&dir.join(live_run).join("run.mcap")).unwrap();
        let psd: Vec<PsdSnapshot> = rec.payloads(PSD).unwrap();
        let cmp: Vec<schemas::messages::Comparison> =
            rec.payloads(schemas::topics::COMPARISON).unwrap();
        let points = row["windows"].as_array().unwrap();
        assert_eq!(points.len(), psd.len(), "{live_run}");
        for ((p, s), c) in points.iter().zip(&psd).zip(&cmp) {
            let f = |k: &str| p[k].as_f64().unwrap();
            assert_eq!(
                (
                    f("t_s"),
                    f("pbe_mu0"),
                    f("pbe_mu2_m6"),
                    f("l1_over_poisson")
                ),
                (s.t_s, s.mu0, s.mu2_m6, c.l1_over_poisson),
                "{live_run}: window {}",
                s.window
            );
        }
    }
    assert!(
        std::fs::read_to_string(refed.join("refeed.svg"))
            .unwrap()
            .contains("shear:per-pair")
    );

    // the seed-to-seed yardstick: the run against itself is 0 at every
    // window, a run with another seed is not; a run of another scene (here
    // another feed) is refused by name
    let other = dir.join("seed2.toml");
    let text =
        format!("{base}\n[coupler]\nk0_size = \"constant\"\n").replace("seed = ", "seed = 1");
    std::fs::write(&other, text).unwrap();
    live(
        &other,
        &dir.join("seed2"),
        &format!("e2e-k0-seed2-{}", std::process::id()),
    );
    common::run_ok(
        Command::new(bin("coupler"))
            .arg("refeed")
            .arg(dir.join("constant"))
            .args(["--feed", "shear:constant", "--seed-runs"])
            .arg(dir.join("constant"))
            .arg(dir.join("seed2"))
            .args(["--at", "6", "--out"])
            .arg(&refed),
    );
    let all: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(refed.join("refeed.json")).unwrap()).unwrap();
    let seeds = all["seed_to_seed"].as_array().unwrap();
    let distances = |k: usize| -> Vec<f64> {
        seeds[k]["windows"]
            .as_array()
            .unwrap()
            .iter()
            .map(|w| w[1].as_f64().unwrap())
            .collect()
    };
    assert_eq!(distances(0).len(), per_pair.len());
    assert!(distances(0).iter().all(|&d| d == 0.0), "{:?}", distances(0));
    assert!(distances(1).last().unwrap() > &0.0, "{:?}", distances(1));
    assert_ne!(seeds[1]["seed"], seeds[0]["seed"]);
    let out = Command::new(bin("coupler"))
        .arg("refeed")
        .arg(dir.join("constant"))
        .args(["--feed", "shear:constant", "--seed-runs"])
        .arg(dir.join("per-pair"))
        .args(["--out"])
        .arg(&refed)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("not a run of the same scene with another seed"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The last PSD snapshot of the run in folder `run`.
fn last_psd(run: &std::path::Path) -> PsdSnapshot {
    Recording::open(&run.join("run.mcap"))
        .unwrap()
        .payloads(PSD)
        .unwrap()
        .pop()
        .unwrap()
}

/// The macro side followed the micro side: its particle number within 5 %
/// of the bed's at the end.
fn assert_macro_number_follows(rec: &Recording, stats: &[StatsWindow]) {
    let psd = rec.messages(PSD).unwrap().pop().unwrap().1;
    let micro_n = common::particles_at_end(stats);
    assert!(
        (psd.mu0 - micro_n as f64).abs() < 0.05 * micro_n as f64,
        "{} vs {micro_n}",
        psd.mu0
    );
}

/// `coupler.collision_kernel = "power"`: each kernel update carries the
/// power a (i^⅓ + j^⅓)^b fitted to the counts so far. The well-mixed
/// scene's collisions come from the shear kernel at η = 400 1/s, so b lies
/// near 3 and a near η (within a few per cent once the counts are in); the
/// PBE integrates with the power kernel and a replay gives the live
/// snapshots bit for bit; the K0 fed is the merges over the collisions the
/// power kernel predicts, beside the shear run's. With `auto` each
/// window feeds the kernel its log line names, as that kernel's run fed it.
#[test]
fn a_power_collision_kernel_is_fed_recorded_and_replays_bit_for_bit() {
    let dir = scratch("power-kernel");
    std::fs::create_dir_all(&dir).unwrap();
    let base = std::fs::read_to_string(repo().join("scenes/quickstart.toml")).unwrap();
    let scene_path = dir.join("power.toml");
    std::fs::write(
        &scene_path,
        base.clone() + "\n[coupler]\ncollision_kernel = \"power\"\n",
    )
    .unwrap();
    live(
        &scene_path,
        &dir.join("out"),
        &format!("e2e-power-{}", std::process::id()),
    );
    live(
        &repo().join("scenes/quickstart.toml"),
        &dir.join("shear"),
        &format!("e2e-power-shear-{}", std::process::id()),
    );
    let kernels = |run: &str| -> Vec<schemas::messages::KernelUpdate> {
        Recording::open(&dir.join(run).join("run.mcap"))
            .unwrap()
            .payloads(KERNEL)
            .unwrap()
    };
    let (power, shear) = (kernels("out"), kernels("shear"));
    assert_eq!(power.len(), shear.len());
    for (p, s) in power.iter().zip(&shear) {
        assert_eq!(s.collision_exponent, 3.0, "the shear run feeds b = 3");
        assert_eq!(s.collision_scale_per_s, 0.0, "the shear run feeds η");
        let a = p.collision_scale_per_s;
        assert!(a > 0.0, "the power run feeds a scale");
        assert!(
            (p.collision_exponent - 3.0).abs() < 0.3 && (a / 400.0 - 1.0).abs() < 0.3,
            "window {}: b = {}, a = {a}",
            p.window,
            p.collision_exponent
        );
        // the same counts, the same shear fit alongside
        assert_eq!(p.eta_per_s, s.eta_per_s, "window {}", p.window);
    }
    let last = power.last().unwrap();
    assert!(
        (last.collision_exponent - 3.0).abs() < 0.05
            && (last.collision_scale_per_s / 400.0 - 1.0).abs() < 0.05,
        "at the end: b = {}, a = {:?}",
        last.collision_exponent,
        last.collision_scale_per_s
    );
    // K0 against the power kernel's predicted collisions: near the shear
    // run's, as the two kernels nearly agree here
    let (kp, ks) = (
        last.k0.coefficients[0],
        shear.last().unwrap().k0.coefficients[0],
    );
    assert!(
        kp > 0.0 && (kp / ks - 1.0).abs() < 0.05,
        "K0 {kp} against {ks}"
    );
    // and the PBE took the power kernel: its last numbers are not the
    // shear run's (the same micro counts, another fed kernel)
    let (pp, ps) = (last_psd(&dir.join("out")), last_psd(&dir.join("shear")));
    assert_ne!(
        pp.numbers, ps.numbers,
        "the power kernel was not integrated"
    );
    assert!(
        (pp.mu0 / ps.mu0 - 1.0).abs() < 0.05,
        "μ0 {} against {}",
        pp.mu0,
        ps.mu0
    );
    common::assert_replays_bit_for_bit(&dir.join("out/run.mcap"));

    // `auto`: each window feeds the one of the two its log line names,
    // exactly as the named kernel's run fed it (the same counts), and the
    // line gives every candidate's AICc
    std::fs::write(
        &scene_path,
        base + "\n[coupler]\ncollision_kernel = \"auto\"\n",
    )
    .unwrap();
    live(
        &scene_path,
        &dir.join("auto"),
        &format!("e2e-power-auto-{}", std::process::id()),
    );
    let auto = kernels("auto");
    let lines = kernel_choices(&dir.join("auto/run.mcap"));
    assert_eq!(lines.len(), auto.len(), "one line a window: {lines:?}");
    for ((a, line), (p, s)) in auto.iter().zip(&lines).zip(power.iter().zip(&shear)) {
        assert!(line.starts_with(&format!("window {} ", a.window)), "{line}");
        let fed = line.split("collision kernel ").nth(1).unwrap_or_default();
        if fed.starts_with("power") {
            assert_eq!(a, p, "{line}");
        } else {
            assert!(fed.starts_with("shear"), "{line}");
            assert_eq!(a, s, "{line}");
        }
        assert!(
            !fed.contains("AICc") || (fed.contains("shear ") && fed.contains("power ")),
            "{line}"
        );
    }
    // the counts come from the shear kernel: by the end it is the one fed
    assert!(
        lines
            .last()
            .unwrap()
            .contains("collision kernel shear: the lower AICc"),
        "{lines:?}"
    );
    common::assert_replays_bit_for_bit(&dir.join("auto/run.mcap"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The well-mixed scene whose pairs collide at η V0 (i^⅓ + j^⅓)², not by
/// the shear kernel: `collision_kernel = "auto"` feeds the power law at
/// every window, its exponent's interval at the end covers the true 2,
/// and the PBE fed it follows the exact process (the micro side's
/// Marcus–Lushnikov sample): μ2 within 2 % and the class numbers within
/// 0.5 of the sample's Poisson noise at 10, 20 and 30 s (measured: 0.7,
/// 0.4, 0.3 % and 0.23, 0.31, 0.30; one seed, so these pin that sample).
/// The same scene fed the shear kernel drifts: μ2 +12 % and a distance
/// of 0.99 at 30 s, both over twice the auto run's.
#[test]
fn auto_finds_a_well_mixed_scenes_power_kernel_and_its_pbe_follows_the_process() {
    let dir = scratch("auto-power");
    std::fs::create_dir_all(&dir).unwrap();
    let scene = repo().join("scenes/well-mixed-power.toml");
    let text = std::fs::read_to_string(&scene).unwrap();
    let shear_scene = dir.join("shear.toml");
    std::fs::write(
        &shear_scene,
        text.replace(
            "collision_kernel = \"auto\"",
            "collision_kernel = \"shear\"",
        ),
    )
    .unwrap();
    live(
        &scene,
        &dir.join("auto"),
        &format!("e2e-auto-power-{}", std::process::id()),
    );
    live(
        &shear_scene,
        &dir.join("shear"),
        &format!("e2e-auto-shear-{}", std::process::id()),
    );
    let rec = |run: &str| Recording::open(&dir.join(run).join("run.mcap")).unwrap();
    let lines = kernel_choices(&dir.join("auto/run.mcap"));
    assert_eq!(lines.len(), 30, "{lines:?}");
    assert!(
        lines
            .iter()
            .all(|l| l.contains("collision kernel power, b = ")),
        "{lines:?}"
    );
    let last = rec("auto").payloads(KERNEL).unwrap().pop().unwrap();
    let b = last.collision_exponent;
    assert!((b - 2.0).abs() < 0.02, "b = {b}");
    let interval = lines
        .last()
        .unwrap()
        .split(['[', ']'])
        .nth(1)
        .unwrap()
        .to_owned();
    let ends: Vec<f64> = interval.split(", ").map(|x| x.parse().unwrap()).collect();
    assert!(ends[0] < 2.0 && 2.0 < ends[1], "{interval}");

    let comparisons = |run: &str| -> Vec<schemas::messages::Comparison> {
        rec(run).payloads(schemas::topics::COMPARISON).unwrap()
    };
    let (auto, shear) = (comparisons("auto"), comparisons("shear"));
    for t in [10.0, 20.0, 30.0] {
        let c = auto.iter().find(|c| c.t_s == t).unwrap();
        assert!(
            c.rel_diff_mu2.abs() < 0.02 && c.l1_over_poisson < 0.5,
            "t = {t}: {c:?}"
        );
    }
    let (a, s) = (auto.last().unwrap(), shear.last().unwrap());
    assert!(
        s.rel_diff_mu2 > 2.0 * a.rel_diff_mu2.abs().max(0.02)
            && s.l1_over_poisson > 2.0 * a.l1_over_poisson,
        "shear {s:?} against auto {a:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The `auto` kernel's log lines of a recording, one a window: "window k
/// (t = … s): collision kernel …".
fn kernel_choices(mcap: &std::path::Path) -> Vec<String> {
    Recording::open(mcap)
        .unwrap()
        .payloads(schemas::topics::LOG)
        .unwrap()
        .into_iter()
        .map(|l| l.message)
        .filter(|m| m.contains("collision kernel"))
        .collect()
}
