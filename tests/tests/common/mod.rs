//! Shared helpers of the end-to-end tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A binary of the workspace, built in the same profile as this test
/// (target/<profile>/deps/<test> → target/<profile>/<name>).
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap().parent().unwrap();
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is missing: build the binaries first (cargo build --release --workspace --bins)",
        path.display()
    );
    path
}

pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_owned()
}

/// A fresh scratch directory for one test.
pub fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fbagg-e2e-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs `cmd` and insists that it succeeds.
pub fn run_ok(cmd: &mut Command) -> Output {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{cmd:?} failed with {}\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// `coupler live SCENE --out OUT --run-id ID --quiet`, not yet started.
pub fn live_command(scene: &Path, out: &Path, run_id: &str) -> Command {
    let mut c = Command::new(bin("coupler"));
    c.arg("live")
        .arg(scene)
        .arg("--out")
        .arg(out)
        .arg("--run-id")
        .arg(run_id)
        .arg("--quiet");
    c
}

/// `coupler live SCENE --out OUT --run-id ID --quiet`, which must succeed.
pub fn live(scene: &Path, out: &Path, run_id: &str) -> Output {
    run_ok(&mut live_command(scene, out, run_id))
}

/// Every channel's sequence numbers in `rec` are 0, 1, 2, … with no gap.
pub fn assert_gapless(rec: &schemas::reader::Recording, context: &str) {
    for c in &schemas::topics::CHANNELS {
        let seq: Vec<u64> = rec
            .entries
            .iter()
            .filter(|e| e.topic == c.topic)
            .map(|e| e.header.sequence)
            .collect();
        assert_eq!(
            seq,
            (0..seq.len() as u64).collect::<Vec<_>>(),
            "{context}: {}",
            c.topic
        );
    }
}

/// `macro-pbe replay MCAP --expect-identical` reproduces the live PSD
/// snapshots bit for bit: every one the recording holds is compared (the
/// count the tool prints is the recording's own), and none differs.
pub fn assert_replays_bit_for_bit(mcap: &Path) {
    let out = run_ok(
        Command::new(bin("macro-pbe"))
            .arg("replay")
            .arg(mcap)
            .arg("--expect-identical"),
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("max_abs_diff = 0e0"), "{text}");
    let snapshots = schemas::reader::Recording::open(mcap)
        .unwrap()
        .messages(schemas::topics::PSD)
        .unwrap()
        .len();
    assert!(snapshots > 0, "{}: no PSD snapshot", mcap.display());
    assert!(
        text.contains(&format!("({snapshots} snapshots compared)")),
        "{snapshots} recorded snapshots, not all compared: {text}"
    );
}

/// `coupler report MCAP --out DIR` writes a page and its six figures, each
/// with real content (lines or cells), all linked from the page.
pub fn assert_report_renders(mcap: &Path, report: &Path) {
    run_ok(
        Command::new(bin("coupler"))
            .arg("report")
            .arg(mcap)
            .arg("--out")
            .arg(report),
    );
    let html = std::fs::read_to_string(report.join("index.html")).unwrap();
    for fig in [
        "collision-surface",
        "eta",
        "aggregation-rate",
        "distributions",
        "moments",
        "wall-time",
    ] {
        let svg = std::fs::read_to_string(report.join(format!("{fig}.svg"))).unwrap();
        assert!(
            html.contains(&format!("{fig}.svg")),
            "{fig} not on the page"
        );
        let marks = data_marks(&svg);
        assert!(
            marks.lines > 0 || marks.circles >= 3 || marks.filled >= 2,
            "{fig}.svg draws no data: {marks:?}"
        );
        assert!(
            svg.matches("<text").count() >= 5,
            "{fig}.svg has no axis labels"
        );
    }
}

/// What a chart draws beyond its frame: series lines (a coloured polyline
/// of three or more points; axes, ticks and legend swatches are black or
/// two points), markers, and filled bars or cells (a coloured rect; the
/// background is white).
#[derive(Debug, Default)]
pub struct DataMarks {
    pub lines: usize,
    pub circles: usize,
    pub filled: usize,
}

pub fn data_marks(svg: &str) -> DataMarks {
    let attr = |el: &str, name: &str| -> Option<String> {
        let at = el.find(&format!(" {name}=\""))? + name.len() + 3;
        Some(el[at..].split('"').next()?.to_owned())
    };
    let mut m = DataMarks::default();
    for el in svg.split('<').skip(1) {
        let el = el.split('>').next().unwrap_or("");
        if el.starts_with("polyline") {
            let stroke = attr(el, "stroke").unwrap_or_default();
            let points = attr(el, "points").unwrap_or_default();
            if stroke != "#000000" && stroke != "none" && points.split_whitespace().count() >= 3 {
                m.lines += 1;
            }
        } else if el.starts_with("circle") {
            m.circles += 1;
        } else if el.starts_with("rect") {
            let fill = attr(el, "fill").unwrap_or_default();
            let width: f64 = attr(el, "width")
                .and_then(|w| w.parse().ok())
                .unwrap_or(0.0);
            if !matches!(
                fill.as_str(),
                "#FFFFFF" | "#ffffff" | "white" | "none" | "#000000"
            ) && width > 0.0
            {
                m.filled += 1;
            }
        }
    }
    m
}

/// SIGINT to the process group of `child` (spawned with `process_group(0)`),
/// as a terminal's Ctrl-C.
pub fn ctrl_c_group(child: &std::process::Child) {
    // SAFETY: kill(2) on the process group the test created.
    unsafe {
        libc::kill(-(child.id() as libc::pid_t), libc::SIGINT);
    }
}

/// Every checkpoint boundary a finished run left in `run` is complete
/// (none that could never complete, e.g. after the micro side left lockstep).
pub fn assert_only_complete_boundaries(run: &Path) {
    let dir = run.join(schemas::checkpoint::DIR_NAME);
    let entries = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: no checkpoints folder: {e}", dir.display()));
    let done = schemas::checkpoint::complete(&dir);
    assert_eq!(
        entries.count(),
        done.len(),
        "incomplete boundaries beside {:?} in {}",
        done.iter().map(|(w, _)| w).collect::<Vec<_>>(),
        run.display()
    );
}

/// The three-terminal start's first two: macro-pbe and micro-dpm started
/// by hand for `scene` under `run_id` (stderr captured), before the
/// coupler attaches to them.
pub fn start_peers(scene: &Path, run_id: &str) -> Vec<std::process::Child> {
    ["macro-pbe", "micro-dpm"]
        .iter()
        .map(|p| {
            Command::new(bin(p))
                .arg("run")
                .arg(scene)
                .arg("--run-id")
                .arg(run_id)
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect()
}

/// Waits for `child` to exit; kills it and fails, saying `what`, after
/// `limit`. Returns its status and the time waited.
pub fn wait_within(
    child: &mut std::process::Child,
    limit: std::time::Duration,
    what: &str,
) -> (std::process::ExitStatus, std::time::Duration) {
    let start = std::time::Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return (s, start.elapsed());
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            panic!("{what}: still running after {limit:?}");
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
}

/// The particles of the micro side at the end of its last window.
pub fn particles_at_end(stats: &[schemas::messages::StatsWindow]) -> u64 {
    stats
        .last()
        .expect("a window")
        .counts_t1
        .iter()
        .map(|c| c.count)
        .sum()
}

/// Held by each timing test of a test binary, so that its timing tests run
/// one at a time (cargo runs the binaries one after another, so none runs
/// beside another binary's bed simulation either).
pub fn alone() -> std::sync::MutexGuard<'static, ()> {
    static ALONE: std::sync::Mutex<()> = std::sync::Mutex::new(());
    ALONE
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

// ---- moments from a run's own progress (its checkpoint boundaries) ----

/// Boundaries in `run/checkpoints`: (complete ones, ones with a
/// temporary file), by windows done.
pub fn boundaries(run: &Path) -> (Vec<u32>, Vec<u32>) {
    let (mut done, mut writing) = (Vec::new(), Vec::new());
    let Ok(entries) = std::fs::read_dir(run.join("checkpoints")) else {
        return (done, writing);
    };
    for e in entries.filter_map(|e| e.ok()) {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(w) = name.strip_prefix('w').and_then(|d| d.parse().ok()) else {
            continue;
        };
        let files: Vec<String> = std::fs::read_dir(e.path())
            .map(|r| {
                r.filter_map(|f| f.ok())
                    .map(|f| f.file_name().to_string_lossy().into_owned())
                    .collect()
            })
            .unwrap_or_default();
        if ["micro.ckpt", "macro.ckpt", "coupler.ckpt"]
            .iter()
            .all(|f| files.iter().any(|g| g == f))
        {
            done.push(w);
        }
        if files.iter().any(|f| f.ends_with(".tmp")) {
            writing.push(w);
        }
    }
    done.sort();
    writing.sort();
    (done, writing)
}

/// Whether a boundary after `windows` has a folder in `run/checkpoints`
/// (some process has begun to write it).
pub fn begun_after(run: &Path, windows: u32) -> bool {
    std::fs::read_dir(run.join(schemas::checkpoint::DIR_NAME)).is_ok_and(|entries| {
        entries.filter_map(|e| e.ok()).any(|e| {
            e.file_name()
                .to_str()
                .and_then(|n| n.strip_prefix('w'))
                .and_then(|d| d.parse::<u32>().ok())
                .is_some_and(|w| w > windows)
        })
    })
}

/// Polls `what` every 2 ms for up to 120 s.
pub fn wait_for(what: &str, mut ok: impl FnMut() -> bool) {
    let start = std::time::Instant::now();
    while !ok() {
        assert!(
            start.elapsed() < std::time::Duration::from_secs(120),
            "{what}: never"
        );
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
}

/// The seed of a test's kill moments: `FBAGG_TEST_SEED` replays one,
/// else one from the clock. Printed, so that a failure names it.
pub fn seed(what: &str) -> u64 {
    let s = std::env::var("FBAGG_TEST_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(schemas::wall_clock_ns);
    eprintln!("{what}: seed {s} (FBAGG_TEST_SEED={s} replays its kill moments)");
    s
}

/// splitmix64: the next pseudo-random number of `state`.
pub fn next(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Where in the run's own progress a kill falls: once the boundary after
/// `windows` windows is complete, either at once or once the next boundary
/// has begun to be written (a process inside its checkpoint, or past it).
#[derive(Debug, Clone, Copy)]
pub struct KillPoint {
    pub windows: u32,
    pub inside_next: bool,
}

/// `kills` kill points, in order, among the boundaries before `last` (the
/// whole run's last boundary), each at least two boundaries before it, so
/// that the run cannot end before its kill.
pub fn kill_points(seed: u64, kills: usize, first: u32, last: u32, step: u32) -> Vec<KillPoint> {
    let mut state = seed;
    let mut points = Vec::new();
    let mut lo = first;
    for k in 0..kills {
        // leave room for the kills after this one
        let left = (kills - 1 - k) as u32;
        let hi = last.saturating_sub(step * (left + 2));
        assert!(
            hi >= lo,
            "{kills} kills do not fit between boundaries {first} and {last}"
        );
        let n = (hi - lo) / step + 1;
        let windows = lo + step * (next(&mut state) % u64::from(n)) as u32;
        points.push(KillPoint {
            windows,
            inside_next: next(&mut state) % 2 == 1,
        });
        lo = windows + step;
    }
    points
}

/// What `@mcap/core`'s indexed reader (the one Foxglove and Lichtblick
/// read files through) makes of one recording file.
#[derive(Debug, serde::Deserialize)]
pub struct IndexedView {
    pub file: String,
    /// The file's span as the apps take it: earliest chunk start, latest
    /// chunk end, ns.
    pub start_ns: Option<String>,
    pub end_ns: Option<String>,
    /// Its messages' first and last log times, ns.
    pub first_ns: Option<String>,
    pub last_ns: Option<String>,
    /// Messages per channel, and the channels the file declares.
    pub channels: std::collections::BTreeMap<String, u64>,
    pub declared: Vec<String>,
    /// Messages whose JSON payload did not parse.
    pub undecoded: u64,
}

/// Each file read through `@mcap/core` (`node tests/js/check_index.mjs`;
/// `scripts/test` installs it): panics unless every file opens and reads.
pub fn indexed_views(files: &[PathBuf]) -> Vec<IndexedView> {
    let script = repo().join("tests/js/check_index.mjs");
    assert!(
        repo().join("tests/js/node_modules/@mcap/core").exists(),
        "@mcap/core is missing: npm ci --prefix tests/js (scripts/test does it)"
    );
    let out = Command::new("node")
        .arg(&script)
        .args(files)
        .output()
        .expect("node (Node.js) is needed to read recordings as Foxglove does");
    assert!(
        out.status.success(),
        "@mcap/core refused {files:?}:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// Every file reads through `@mcap/core`, its timeline starting at its
/// first message and ending at its last, every payload parsing.
pub fn assert_indexed_spans(files: &[PathBuf], context: &str) {
    for v in indexed_views(files) {
        assert_eq!(
            v.undecoded, 0,
            "{context}: {}: payloads that do not parse",
            v.file
        );
        assert!(v.first_ns.is_some(), "{context}: {}: no message", v.file);
        assert_eq!(
            (&v.start_ns, &v.end_ns),
            (&v.first_ns, &v.last_ns),
            "{context}: {}: the indexed reader's span is not its messages' (Foxglove would show an empty timeline)",
            v.file
        );
    }
}

/// `src` with `time.checkpoint_every_s = every`, written into `dir`.
pub fn with_checkpoints(src: &Path, every: f64, dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(src).unwrap();
    assert!(text.contains("\n[time]\n"), "{}", src.display());
    let text = text.replacen(
        "\n[time]\n",
        &format!("\n[time]\ncheckpoint_every_s = {every}\n"),
        1,
    );
    let path = dir.join("scene.toml");
    std::fs::write(&path, text).unwrap();
    path
}
