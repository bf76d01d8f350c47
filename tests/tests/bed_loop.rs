//! End to end with the fluidized-bed DPM: `coupler live` runs a bed scene
//! exactly as the well-mixed one (same channels, same recording), the
//! windows carry the bed's collision counts, bed volume and pressure drop,
//! and the PBE replays bit for bit.

use std::process::Command;

mod common;
use common::{bin, live, repo, run_ok as run, scratch};

use schemas::messages::{RunDescription, StatsWindow};
use schemas::reader::Recording;
use schemas::scene::Scene;
use schemas::topics::{GAS, KERNEL, PARTICLES, RUN, STATS};

/// The particles' and the gas's weight over the cross-section, Pa: what a
/// fluidized bed's pressure drop carries.
fn weight_per_area_pa(scene: &Scene) -> f64 {
    let b = scene.bed.as_ref().unwrap();
    let solids_m3 = scene.solids_volume_m3();
    let gas_m3 = b.width_m * b.depth_m * b.height_m - solids_m3;
    (solids_m3 * scene.particles.density_kg_m3 + gas_m3 * b.gas_density_kg_m3) * b.gravity_m_s2
        / (b.width_m * b.depth_m)
}

/// A window's pressure drop carries the bed's weight within what a 0.1 s
/// window of a mini bed moves (measured 0.75–1.19 of the weight over the
/// two mini beds' windows: the bed's momentum changes within a window); a
/// bed the gas does not hold up (drag or pressure force lost) falls far
/// below. The mean over the run's windows is held tighter in
/// [`mean_carries_its_weight`]; micro-dpm's pressure_drop tests hold long
/// averages over seeds.
fn carries_its_weight(w: &StatsWindow, weight_pa: f64) {
    let ratio = w.pressure_drop_pa / weight_pa;
    assert!(
        (0.6..1.4).contains(&ratio),
        "window {}: pressure drop {:.1} Pa against the weight {weight_pa:.1} Pa over the cross-section",
        w.window,
        w.pressure_drop_pa
    );
}

/// The windows' mean pressure drop within 20 % of the weight (measured
/// −5.9 % and −3.6 % over 0.4 s of the two mini beds).
fn mean_carries_its_weight(stats: &[StatsWindow], weight_pa: f64) {
    let mean = stats.iter().map(|w| w.pressure_drop_pa).sum::<f64>() / stats.len() as f64;
    assert!(
        (mean / weight_pa - 1.0).abs() < 0.2,
        "mean pressure drop {mean:.1} Pa against the weight {weight_pa:.1} Pa"
    );
}

#[test]
fn a_bed_scene_runs_through_the_coupled_loop() {
    let dir = scratch("bed");
    let scene_path = repo().join("scenes/pseudo3d-mini.toml");
    let scene = Scene::from_file(&scene_path).unwrap();
    let out = live(
        &scene_path,
        &dir,
        &format!("e2e-bed-{}", std::process::id()),
    );
    // a fluidized bed: binary collisions, no warning
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("enduring contacts"), "{stderr}");
    let mcap = dir.join("run.mcap");
    // the run's Foxglove layout, its bed camera on the mini bed's middle
    // (0.03 × 0.01 × 0.09 m)
    let layout: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("foxglove-layout.json")).unwrap()).unwrap();
    let offset: Vec<f64> = layout["configById"]["3D!bed"]["cameraState"]["targetOffset"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let want = [0.015, 0.005, 0.045];
    assert!(
        offset.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12),
        "{offset:?}"
    );

    let py = run(Command::new("python3")
        .arg(repo().join("tests/py/check_mcap.py"))
        .arg(&mcap));
    let summary: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    let windows = scene.windows() as u64;
    for ch in [
        "/micro/stats",
        "/coupler/kernel",
        "/macro/psd",
        "/foxglove/collisions",
    ] {
        assert_eq!(summary["channels"][ch], windows, "{ch}");
    }
    // particle snapshots every 50 ms from t = 0 to the end
    assert_eq!(summary["channels"]["/micro/particles"], 13);
    assert_eq!(summary["channels"]["/micro/gas"], 13);
    assert_eq!(
        summary["finished"],
        serde_json::json!(["coupler", "macro-pbe", "micro-dpm"])
    );

    let rec = Recording::open(&mcap).unwrap();
    common::assert_gapless(&rec, "bed run");
    let run_desc: RunDescription = rec.messages(RUN).unwrap().pop().unwrap().1;
    assert_eq!(run_desc.model, "pseudo3d-bed");
    assert_eq!(run_desc.bed.width_m, 0.03);
    let stats: Vec<StatsWindow> = rec.payloads(STATS).unwrap();
    let b = scene.bed.as_ref().unwrap();
    let volume_units = |c: &[schemas::messages::ClassCount]| -> u64 {
        c.iter().map(|c| c.class as u64 * c.count).sum()
    };
    let v_initial = volume_units(&run_desc.initial);
    for w in &stats {
        let collisions: u64 = w.pairs.iter().map(|p| p.collisions).sum();
        assert!(
            collisions > 1000,
            "window {}: {collisions} collisions",
            w.window
        );
        // the bed volume is width × depth × the mean particle height [T4]
        assert!(w.mean_bed_height_m > 0.0 && w.mean_bed_height_m < b.height_m);
        let v = b.width_m * b.depth_m * w.mean_bed_height_m;
        assert!((w.bed_volume_m3 - v).abs() < 1e-12 * v);
        carries_its_weight(w, weight_per_area_pa(&scene));
        // aggregation keeps the particle volume exactly
        assert_eq!(volume_units(&w.counts_t1), v_initial);
        let merged: u64 = w.pairs.iter().map(|p| p.aggregations).sum();
        assert_eq!(merged as usize, w.merges.len());
    }
    mean_carries_its_weight(&stats, weight_per_area_pa(&scene));
    assert!(
        stats.iter().map(|w| w.merges.len()).sum::<usize>() > 0,
        "p = 0.01 from 0.3 s must merge something"
    );
    let clouds = rec.messages(PARTICLES).unwrap();
    let (h, cloud) = clouds.last().unwrap();
    assert_eq!(h.log_time_ns, schemas::sim_time_ns(0.6));
    assert_eq!(cloud.point_stride, 14);
    let n_last = common::particles_at_end(&stats);
    assert_eq!(
        cloud.data.len() as u64,
        14 * n_last,
        "one point per live particle"
    );
    // the gas grid: 6 × 18 cells of porosity, speed and pressure; the
    // bed's porosity lies in (0, 1], the freeboard's is 1
    let (_, gas) = rec.messages(GAS).unwrap().pop().unwrap();
    assert_eq!((gas.column_count, gas.cell_stride), (6, 12));
    assert_eq!(gas.data.len(), 6 * 18 * 12);
    let porosity: Vec<f32> = gas
        .data
        .chunks(12)
        .map(|c| f32::from_le_bytes(c[0..4].try_into().unwrap()))
        .collect();
    assert!(
        porosity.iter().all(|&e| e > 0.2 && e <= 1.0),
        "{porosity:?}"
    );
    let bottom_row = porosity[..6].iter().sum::<f32>() / 6.0;
    assert!(
        bottom_row < 0.8 && *porosity.last().unwrap() == 1.0,
        "{porosity:?}"
    );
    let last = rec.messages(KERNEL).unwrap().pop().unwrap().1;
    // the exact Poisson interval of η around its estimate: for N
    // collisions its width is 2 · 1.96 / √N of η to within a few per cent
    // at N > 10³ (the normal limit of the Poisson bounds)
    let ci = last.eta_ci95;
    assert!(ci.lo < last.eta_per_s && last.eta_per_s < ci.hi, "{last:?}");
    let width = (ci.hi - ci.lo) / last.eta_per_s;
    let normal = 2.0 * 1.96 / (last.collisions as f64).sqrt();
    assert!(
        last.collisions > 1000 && (width / normal - 1.0).abs() < 0.05,
        "η interval {width:.3e} of η against 2·1.96/√N = {normal:.3e} (N = {})",
        last.collisions
    );

    common::assert_replays_bit_for_bit(&mcap);

    // the report renders for a bed recording: a page and its figures
    common::assert_report_renders(&mcap, &dir.join("report"));
    // and says how many merge attempts found no room
    let (merged, refused) = stats
        .iter()
        .flat_map(|w| &w.pairs)
        .fold((0, 0), |(m, r), p| (m + p.aggregations, r + p.refusals));
    let html = std::fs::read_to_string(dir.join("report/index.html")).unwrap();
    // (in this dense bed most attempts find a neighbour in the way)
    assert!(refused > merged, "{refused} refused, {merged} merged");
    assert!(
        html.contains(&format!(
            "refused for lack of room</th><td>{refused} of {}",
            merged + refused
        )),
        "the report does not show the {refused} refusals"
    );
    // its least-squares η says why it is not the table's
    assert!(
        html.contains("`coupler table` measures a scene with aggregation off"),
        "the report does not say why its least squares differs from the table's"
    );
    // three windows with aggregation on: too few for the rate fits, and
    // the chart says so instead of drawing an empty legend
    let rate = std::fs::read_to_string(dir.join("report/aggregation-rate.svg")).unwrap();
    let active = stats
        .iter()
        .filter(|w| w.t0_s >= scene.time.aggregation_from_s)
        .count();
    assert!(
        active < 4,
        "{active} windows aggregated: the test needs a run too short to fit"
    );
    assert!(
        rate.contains("no fits [T6.2]: they need 4 windows with aggregation on"),
        "the aggregation chart does not say why it has no fits"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The 3D bed (gas in 3D) runs through the same loop: the run says
/// `bed3d`, the windows carry its collisions and pressure drop, the gas
/// grid on the bus is the depth-averaged front view (5 × 15 cells), and the
/// PBE replays bit for bit.
#[test]
#[ignore = "slow: ~35 s, a 3D bed through the live loop"]
fn a_3d_bed_scene_runs_through_the_coupled_loop() {
    let dir = scratch("bed3d");
    let scene_path = repo().join("scenes/bed3d-mini.toml");
    let scene = Scene::from_file(&scene_path).unwrap();
    live(
        &scene_path,
        &dir,
        &format!("e2e-bed3d-{}", std::process::id()),
    );
    let mcap = dir.join("run.mcap");
    let rec = Recording::open(&mcap).unwrap();
    common::assert_gapless(&rec, "3D bed run");
    let run_desc: RunDescription = rec.messages(RUN).unwrap().pop().unwrap().1;
    assert_eq!(run_desc.model, "bed3d");
    assert_eq!(run_desc.bed.depth_m, 0.03);
    let stats: Vec<StatsWindow> = rec.payloads(STATS).unwrap();
    assert_eq!(stats.len(), scene.windows() as usize);
    for w in &stats {
        let collisions: u64 = w.pairs.iter().map(|p| p.collisions).sum();
        assert!(
            collisions > 1000,
            "window {}: {collisions} collisions",
            w.window
        );
        carries_its_weight(w, weight_per_area_pa(&scene));
    }
    mean_carries_its_weight(&stats, weight_per_area_pa(&scene));
    let (_, gas) = rec.messages(GAS).unwrap().pop().unwrap();
    assert_eq!((gas.column_count, gas.cell_stride), (5, 12));
    assert_eq!(gas.data.len(), 5 * 15 * 12);
    assert_eq!(
        rec.messages(KERNEL).unwrap().len(),
        scene.windows() as usize
    );
    common::assert_replays_bit_for_bit(&mcap);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `micro-dpm snapshot` writes one PNG picture per requested time: the
/// front view at the requested resolution framed in ink, with particles
/// drawn on the panel's background, the depth view beside it and a legend.
#[test]
fn snapshot_writes_png_pictures() {
    let dir = scratch("snapshots");
    let out = run(Command::new(bin("micro-dpm"))
        .arg("snapshot")
        .arg(repo().join("scenes/pseudo3d-mini.toml"))
        .args(["--at", "0,0.05", "--px-per-mm", "4", "--out"])
        .arg(&dir));
    let listed = String::from_utf8_lossy(&out.stdout);
    let files: Vec<&str> = listed.lines().collect();
    assert_eq!(files.len(), 2, "{listed}");
    const PANEL: [u8; 3] = [236, 236, 236];
    for f in files {
        let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(f).unwrap()));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        let px = |x: u32, y: u32| -> [u8; 3] {
            let at = ((y * info.width + x) * 3) as usize;
            [buf[at], buf[at + 1], buf[at + 2]]
        };
        // the front panel: its frame's top is the first row of 100 ink
        // pixels (no text has one); 3 cm × 9 cm at 4 px/mm inside
        let ink = |c: [u8; 3]| c.iter().all(|&v| v < 40);
        let top = 1
            + (0..info.height)
                .find(|&y| (20..120).all(|x| ink(px(x, y))))
                .expect("a front panel's frame");
        let left = 1
            + (0..40)
                .rev()
                .find(|&x| ink(px(x, top + 5)))
                .expect("its left edge");
        assert_eq!(px(left, top + 5), PANEL, "{f}: the panel's background");
        assert!(
            ink(px(left - 1, top + 10)) && ink(px(left + 120, top + 10)),
            "{f}: frame"
        );
        assert!(
            ink(px(left + 10, top + 360)) && !ink(px(left + 10, top + 359)),
            "{f}: 360 px tall"
        );
        // 1500 spheres in the lowest third: a sizeable, not a full, share
        let lit = (left..left + 120)
            .flat_map(|x| (top..top + 360).map(move |y| (x, y)))
            .filter(|&(x, y)| px(x, y) != PANEL)
            .count();
        let share = lit as f64 / (120.0 * 360.0);
        assert!((0.05..0.6).contains(&share), "{f}: {share}");
        // and more beside it: the depth panel and the legend
        assert!(info.width > 2 * 120 + 100, "{f}: {} px wide", info.width);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `micro-dpm snapshot` aggregates as the scene says (as a live run):
/// none before `aggregation_from_s` (0.3 s on the mini bed), merges after,
/// and the merged particles are drawn in their own colour (red, outside
/// the classes' viridis): none at 0.25 s, more than the legend's swatch of
/// it at 0.6 s.
#[test]
fn snapshot_aggregates_as_the_scene_says() {
    let dir = scratch("snapshots-aggregating");
    let out = Command::new(bin("micro-dpm"))
        .arg("snapshot")
        .arg(repo().join("scenes/pseudo3d-mini.toml"))
        .args(["--at", "0.25,0.6", "--px-per-mm", "4", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains(
            "t = 0.25 s: 1500 particles (0 merges since the start; aggregation from 0.3 s)"
        ),
        "{err}"
    );
    let merges: u32 = err
        .split("t = 0.6 s: ")
        .nth(1)
        .and_then(|r| r.split(" particles (").nth(1))
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no line for 0.6 s:\n{err}"));
    assert!(merges > 0, "no merge by the end of the mini bed:\n{err}");
    let listed = String::from_utf8_lossy(&out.stdout);
    let files: Vec<&str> = listed.lines().collect();
    assert_eq!(files.len(), 2, "{listed}");
    const MERGED: [u8; 3] = [215, 48, 39];
    let merged_px: Vec<usize> = files
        .iter()
        .map(|f| {
            let decoder =
                png::Decoder::new(std::io::BufReader::new(std::fs::File::open(f).unwrap()));
            let mut reader = decoder.read_info().unwrap();
            let mut buf = vec![0; reader.output_buffer_size().unwrap()];
            reader.next_frame(&mut buf).unwrap();
            buf.chunks(3).filter(|c| *c == MERGED).count()
        })
        .collect();
    // the legend's swatch is 14 × 14 px
    assert!(
        merged_px[0] == 0 && merged_px[1] > 14 * 14,
        "merged-colour pixels: {merged_px:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A bed in enduring contacts is said to be one: the mini bed at 0.3 m/s,
/// far below its minimum fluidization, a packing that chatters (~15
/// collisions per particle per flow step; a fluidized bed counts ~0.2).
/// The live run warns on stderr and in the recording's log at its first
/// window, and the report says it beside η, naming the fix.
#[test]
#[ignore = "slow: ~25 s, a packed bed through the live loop"]
fn a_packed_bed_is_warned_of_as_enduring_contacts() {
    let dir = scratch("bed-packed");
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(repo().join("scenes/pseudo3d-mini.toml")).unwrap();
    let edited: String = text
        .lines()
        .map(|l| match l.split(" = ").next() {
            Some("inflow_m_s") => "inflow_m_s = 0.3".to_owned(),
            Some("end_s") => "end_s = 0.13".to_owned(),
            Some("window_s") => "window_s = 0.01".to_owned(),
            Some("statistics_from_s") => "statistics_from_s = 0.1".to_owned(),
            Some("aggregation_from_s") => "aggregation_from_s = 0.1".to_owned(),
            _ => l.to_owned(),
        })
        .map(|l| l + "\n")
        .collect();
    let scene = dir.join("mini-packed.toml");
    std::fs::write(&scene, edited).unwrap();
    let run_dir = dir.join("run");
    let out = live(
        &scene,
        &run_dir,
        &format!("e2e-bed-packed-{}", std::process::id()),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("warning: window 0")
            && stderr.contains("collisions per particle per flow step")
            && stderr.contains("soft-sphere"),
        "{stderr}"
    );
    assert_eq!(
        stderr.matches("enduring contacts").count(),
        1,
        "warned once: {stderr}"
    );
    let rec = Recording::open(&run_dir.join("run.mcap")).unwrap();
    let logs: Vec<schemas::foxglove::Log> = rec.payloads(schemas::topics::LOG).unwrap();
    assert!(
        logs.iter()
            .any(|l| l.level == schemas::foxglove::WARNING
                && l.message.contains("enduring contacts")),
        "{logs:?}"
    );
    let o = run(Command::new(bin("coupler"))
        .arg("report")
        .arg(&run_dir)
        .arg("--out")
        .arg(dir.join("report")));
    assert!(String::from_utf8_lossy(&o.stderr).contains("coupler report: warning:"));
    let html = std::fs::read_to_string(dir.join("report/index.html")).unwrap();
    assert!(
        html.contains("warning: enduring contacts"),
        "the report's summary"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
