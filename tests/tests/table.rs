//! `coupler table` end to end: it runs a bed scene's micro side, fits η with
//! both estimators, writes a CSV row and the two figures, and `--resume`
//! keeps finished rows without running them again.

use std::path::Path;
use std::process::Command;

mod common;
use common::{bin, repo, run_ok as run, scratch};

/// `coupler table SCENES` over 0.1–0.2 s in 4 windows, into `out`.
fn table_run(scenes: &[&Path], out: &Path, extra: &[&str]) -> std::process::Output {
    run(Command::new(bin("coupler"))
        .arg("table")
        .args(scenes)
        .args([
            "--statistics-from",
            "0.1",
            "--end",
            "0.2",
            "--window",
            "0.025",
        ])
        .args(extra)
        .arg("--out")
        .arg(out))
}

fn field(header: &str, row: &str, name: &str) -> f64 {
    let k = header.split(',').position(|h| h == name).unwrap();
    row.split(',').nth(k).unwrap().parse().unwrap()
}

/// Two scenes at once (`--jobs 2`): both rows, in the order given, and
/// each the same as when run alone.
#[test]
fn the_eta_table_runs_scenes_in_parallel() {
    let dir = scratch("table-jobs");
    let base = std::fs::read_to_string(repo().join("scenes/pseudo3d-mini.toml")).unwrap();
    let other = dir.join("mini-b.toml");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        &other,
        base.replace("name = \"pseudo3d-mini\"", "name = \"mini-b\"")
            .replace("seed = 20261212", "seed = 7"),
    )
    .unwrap();
    let table = |scenes: &[&Path], out: &Path, jobs: &str| {
        table_run(scenes, out, &["--jobs", jobs]);
        std::fs::read_to_string(out.join("eta-table.csv")).unwrap()
    };
    let mini = repo().join("scenes/pseudo3d-mini.toml");
    let both = table(&[&other, &mini], &dir.join("both"), "2");
    let lines: Vec<&str> = both.lines().collect();
    assert_eq!(lines.len(), 3, "{both}");
    assert!(
        lines[1].starts_with("mini-b,") && lines[2].starts_with("pseudo3d-mini,"),
        "{both}"
    );
    // a run is a pure function of its scene: alone, the same numbers
    let alone = table(&[&mini], &dir.join("alone"), "1");
    // every field but wall_s (the header names its column)
    let wall = both
        .lines()
        .next()
        .unwrap()
        .split(',')
        .position(|c| c == "wall_s")
        .unwrap();
    let strip = |l: &str| -> Vec<String> {
        l.split(',')
            .enumerate()
            .filter(|&(k, _)| k != wall)
            .map(|(_, f)| f.to_owned())
            .collect()
    };
    assert_eq!(strip(alone.lines().nth(1).unwrap()), strip(lines[2]));
}

#[test]
fn the_eta_table_runs_fits_and_resumes() {
    let dir = scratch("table");
    let scene = repo().join("scenes/pseudo3d-mini.toml");
    let table = |extra: &[&str]| table_run(&[&scene], &dir, extra);
    table(&[]);
    let csv = std::fs::read_to_string(dir.join("eta-table.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 2, "{csv}");
    // written whole each time (under a temporary name, then renamed)
    assert!(!dir.join("eta-table.csv.tmp").exists());
    let (h, r) = (lines[0], lines[1]);
    assert!(r.starts_with("pseudo3d-mini,1500,3,"), "{r}");
    assert_eq!(field(h, r, "windows"), 4.0);
    let collisions = field(h, r, "collisions");
    let (eta, lo, hi) = (
        field(h, r, "eta_ml_per_s"),
        field(h, r, "eta_ml_lo"),
        field(h, r, "eta_ml_hi"),
    );
    let (blo, bhi) = (field(h, r, "eta_batch_lo"), field(h, r, "eta_batch_hi"));
    let ls = field(h, r, "eta_ls_per_s");
    assert!(collisions > 5000.0, "{collisions} collisions");
    // the exact Poisson interval of ΣN is ±1.96/√ΣN wide about η
    let half = 1.96 / collisions.sqrt();
    assert!(
        (hi / eta - 1.0 - half).abs() < 0.2 * half && (1.0 - lo / eta - half).abs() < 0.2 * half
    );
    // the batch-means interval is about the same η (the table does not
    // mix the estimators up) and wider than the Poisson one: a bed's
    // windows scatter beyond Poisson (bubbles), which is why the table
    // carries both
    assert!(
        ((blo + bhi) / 2.0 / eta - 1.0).abs() < 1e-9,
        "batch means [{blo}, {bhi}] about {eta}"
    );
    assert!(
        bhi - eta > 2.0 * (hi - eta),
        "batch half-width {} against Poisson {}",
        bhi - eta,
        hi - eta
    );
    // the least-squares η sits below the ML one (docs/results: 5–25 %
    // below in every bed row there), by less than 30 %
    assert!(ls < eta && ls > 0.7 * eta, "least squares {ls} vs ML {eta}");
    for svg in ["eta-vs-classes.svg", "eta-vs-volume.svg"] {
        let text = std::fs::read_to_string(dir.join(svg)).unwrap();
        assert!(text.contains("<svg") && text.len() > 5000, "{svg}");
        assert!(text.contains("pseudo3d-mini"), "{svg} has the legend");
    }
    // --resume: the row is kept as it was, nothing is run again
    let out = table(&["--resume"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("0 scenes to run (1 already in"));
    assert_eq!(
        std::fs::read_to_string(dir.join("eta-table.csv")).unwrap(),
        csv
    );
}

/// Soft spheres against hard ones on the mini bed with the same contact
/// parameters (the soft scene, and its twin with the spring and the substep
/// removed: hard spheres with e = 0.98 and friction 0.09), from the same
/// start, η over 0.2–0.3 s in 4 windows: both count the same collisions,
/// within 1 % (measured 38 083 soft against 38 061 hard, η 205.75 against
/// 205.66 1/s). The twins part only as the bed develops; a soft contact
/// counted more than once (chatter) or missed would move the count by far
/// more. README quotes these figures.
#[test]
#[ignore = "slow: ~6 min, the mini bed with soft spheres"]
fn soft_and_hard_spheres_count_the_same_collisions_on_the_mini_bed() {
    let dir = scratch("table-soft-hard");
    let soft = repo().join("scenes/pseudo3d-mini-soft-sphere.toml");
    let text = std::fs::read_to_string(&soft).unwrap();
    let hard_text: String = text
        .lines()
        .filter(|l| {
            !(l.starts_with("model = \"soft-sphere\"")
                || l.starts_with("spring_constant_n_per_m")
                || l.starts_with("particle_step_s"))
        })
        .map(|l| {
            if l.starts_with("name = ") {
                "name = \"mini-hard-twin\"\n".to_owned()
            } else {
                format!("{l}\n")
            }
        })
        .collect();
    assert!(!hard_text.contains("soft-sphere\""), "the twin is hard");
    let hard = dir.join("mini-hard-twin.toml");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(&hard, hard_text).unwrap();
    run(Command::new(bin("coupler"))
        .arg("table")
        .arg(&soft)
        .arg(&hard)
        .args([
            "--statistics-from",
            "0.2",
            "--end",
            "0.3",
            "--window",
            "0.025",
            "--jobs",
            "2",
            "--out",
        ])
        .arg(&dir));
    let csv = std::fs::read_to_string(dir.join("eta-table.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 3, "{csv}");
    let (s, h) = (lines[1], lines[2]);
    assert!(
        s.starts_with("pseudo3d-mini-soft-sphere,") && h.starts_with("mini-hard-twin,"),
        "{csv}"
    );
    for key in ["collisions", "eta_ml_per_s"] {
        let (vs, vh) = (field(lines[0], s, key), field(lines[0], h, key));
        eprintln!(
            "{key}: soft {vs}, hard {vh} ({:+.3} %)",
            100.0 * (vs / vh - 1.0)
        );
        assert!(
            (vs / vh - 1.0).abs() < 0.01,
            "{key}: soft {vs} against hard {vh}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A table whose every row is left out of the figures (here one packed
/// row, 44 collisions per particle per flow step, resumed from its CSV)
/// finishes at once and says why it draws nothing; it used to hang drawing
/// an η axis over no rows.
#[test]
fn a_table_with_no_row_to_draw_finishes_and_says_so() {
    let dir = scratch("table-nothing-to-draw");
    std::fs::create_dir_all(&dir).unwrap();
    let header = "scene,n0,classes,criterion,solids_volume_m3,statistics_from_s,end_s,windows,collisions,eta_ml_per_s,eta_ml_lo,eta_ml_hi,eta_batch_lo,eta_batch_hi,eta_ls_per_s,eta_ls_rel_err,mean_bed_height_m,wall_s";
    // the scene's own times (statistics 0.2–0.6 s, 4 windows: a kept row
    // must be what the table would make): 0.4 s at 1e-4 s, 4000 steps of
    // 1500 particles; 2.64e8 collisions → 44
    let row = "pseudo3d-mini,1500,3,pseudo3d-mini,1.5e-6,0.2,0.6,4,264000000,40000,39990,40010,39000,41000,39500,0.1,0.01,60.0";
    std::fs::write(dir.join("eta-table.csv"), format!("{header}\n{row}\n")).unwrap();
    let mut child = Command::new(bin("coupler"))
        .arg("table")
        .arg(repo().join("scenes/pseudo3d-mini.toml"))
        .args(["--resume", "--out"])
        .arg(&dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if started.elapsed() > std::time::Duration::from_secs(60) {
            let _ = child.kill();
            panic!("coupler table still drawing after 60 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("44.00 collisions per particle per flow step"),
        "{err}"
    );
    assert!(err.contains("no row to draw"), "{err}");
    assert!(!dir.join("eta-vs-volume.svg").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
