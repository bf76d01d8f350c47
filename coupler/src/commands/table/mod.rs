//! `coupler table`: the study's bed-parameter table. Runs each scene's
//! micro side in this process (no bus, no macro solver), fits η to its
//! windows with both estimators, and writes one CSV row per scene as it
//! finishes, then the figures: η against the number of classes, one line
//! per criterion and a panel per N0 (the study's figure), and η against
//! the total particle volume.
//!
//! The times can be shortened from the scenes' own (the study: statistics
//! over 5–15 s); the intervals say what a shorter run costs. Aggregation
//! is off: this measures the collision kernel.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use coupler::estimators::feed::Feeder;
use micro_dpm::Micro;
use plotters::prelude::*;
use schemas::scene::{MicroModel, SceneSource};

pub mod jobs;
mod scene_checkpoint;

use scene_checkpoint::SceneCheckpoint;

/// What the command was asked.
pub struct TableArgs {
    pub scenes: Vec<PathBuf>,
    pub out: PathBuf,
    pub statistics_from_s: Option<f64>,
    pub end_s: Option<f64>,
    pub window_s: Option<f64>,
    pub resume: bool,
    /// Scenes run at once.
    pub jobs: usize,
    /// A task of a job array: write each scene's row to `out/rows/` and
    /// nothing else (`--merge` joins them).
    pub rows_only: bool,
    /// Checkpoint each scene (`DIR/checkpoints/<scene>.ckpt`).
    pub checkpoints: bool,
}

impl TableArgs {
    /// The options that change a row, as a command line would give them.
    pub fn time_options(&self) -> Vec<String> {
        let mut o = Vec::new();
        for (flag, v) in [
            ("--statistics-from", self.statistics_from_s),
            ("--end", self.end_s),
            ("--window", self.window_s),
        ] {
            if let Some(v) = v {
                o.push(flag.to_owned());
                o.push(v.to_string());
            }
        }
        o
    }
}

/// One scene's row.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub scene: String,
    pub n0: u64,
    pub classes: usize,
    pub criterion: String,
    pub solids_volume_m3: f64,
    pub statistics_from_s: f64,
    pub end_s: f64,
    pub windows: u32,
    pub collisions: u64,
    pub eta_ml_per_s: f64,
    pub eta_ml_lo: f64,
    pub eta_ml_hi: f64,
    pub eta_batch_lo: f64,
    pub eta_batch_hi: f64,
    pub eta_ls_per_s: f64,
    pub eta_ls_rel_err: f64,
    pub mean_bed_height_m: f64,
    pub wall_s: f64,
}

const HEADER: &str = "scene,n0,classes,criterion,solids_volume_m3,statistics_from_s,end_s,windows,collisions,eta_ml_per_s,eta_ml_lo,eta_ml_hi,eta_batch_lo,eta_batch_hi,eta_ls_per_s,eta_ls_rel_err,mean_bed_height_m,wall_s";

impl Row {
    /// Collisions per particle per flow step `dt_s` over the statistics.
    pub fn collisions_per_particle_step(&self, dt_s: f64) -> f64 {
        let steps = (self.end_s - self.statistics_from_s) / dt_s;
        self.collisions as f64 / (self.n0 as f64 * steps.max(1.0))
    }

    fn csv(&self) -> String {
        format!(
            "{},{},{},{},{:e},{},{},{},{},{},{},{},{},{},{},{},{},{:.1}",
            self.scene,
            self.n0,
            self.classes,
            self.criterion,
            self.solids_volume_m3,
            self.statistics_from_s,
            self.end_s,
            self.windows,
            self.collisions,
            self.eta_ml_per_s,
            self.eta_ml_lo,
            self.eta_ml_hi,
            self.eta_batch_lo,
            self.eta_batch_hi,
            self.eta_ls_per_s,
            self.eta_ls_rel_err,
            self.mean_bed_height_m,
            self.wall_s
        )
    }

    fn parse(line: &str, file: &Path, number: usize) -> Result<Self> {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != HEADER.split(',').count() {
            bail!(
                "{} line {number}: {} fields, expected {} ({HEADER}); remove the file or drop --resume",
                file.display(),
                f.len(),
                HEADER.split(',').count()
            );
        }
        let num = |k: usize| -> Result<f64> {
            f[k].parse::<f64>().with_context(|| {
                format!(
                    "{} line {number}: field {} = {:?} is not a number",
                    file.display(),
                    k + 1,
                    f[k]
                )
            })
        };
        Ok(Row {
            scene: f[0].into(),
            n0: num(1)? as u64,
            classes: num(2)? as usize,
            criterion: f[3].into(),
            solids_volume_m3: num(4)?,
            statistics_from_s: num(5)?,
            end_s: num(6)?,
            windows: num(7)? as u32,
            collisions: num(8)? as u64,
            eta_ml_per_s: num(9)?,
            eta_ml_lo: num(10)?,
            eta_ml_hi: num(11)?,
            eta_batch_lo: num(12)?,
            eta_batch_hi: num(13)?,
            eta_ls_per_s: num(14)?,
            eta_ls_rel_err: num(15)?,
            mean_bed_height_m: num(16)?,
            wall_s: num(17)?,
        })
    }
}

/// The criterion of a study scene from its name
/// (`pseudo3d-n15000-i10-equal-volume` → `equal-volume`), else the name.
pub fn criterion_of(name: &str) -> String {
    let parts: Vec<&str> = name.splitn(4, '-').collect();
    if parts.len() == 4 && parts[1].starts_with('n') && parts[2].starts_with('i') {
        parts[3].to_owned()
    } else {
        name.to_owned()
    }
}

/// Runs one scene and fits its η.
pub fn measure(source: &SceneSource, args: &TableArgs) -> Result<Row> {
    let mut scene = source.scene.clone();
    let t = &mut scene.time;
    if let Some(v) = args.statistics_from_s {
        t.statistics_from_s = v;
    }
    if let Some(v) = args.end_s {
        t.end_s = v;
    }
    if let Some(v) = args.window_s {
        t.window_s = v;
    }
    t.aggregation_from_s = t.end_s;
    scene
        .validate()
        .map_err(|e| anyhow::anyhow!("{} with the table's times: {e}", source.display_name()))?;
    if scene.windows() < coupler::estimators::batch_means::MIN_WINDOWS as u32 {
        bail!(
            "{}: {} statistics windows; the batch-means interval needs at least {}: shorten the window or run longer",
            source.display_name(),
            scene.windows(),
            coupler::estimators::batch_means::MIN_WINDOWS
        );
    }
    let started = Instant::now();
    // a killed table goes on from the scene's last checkpoint
    let ckpt = args
        .checkpoints
        .then(|| SceneCheckpoint::new(&args.out, source, args));
    let resumed = match &ckpt {
        Some(c) if args.resume => c.read()?,
        _ => None,
    };
    let mut s = match resumed {
        Some(s) => {
            eprintln!(
                "    {}: resuming from its checkpoint at t = {} s",
                scene.scene.name,
                s.micro.time_s()
            );
            s
        }
        None => scene_checkpoint::SceneState {
            micro: Micro::from_scene(&scene).context("setting up the micro side")?,
            feeder: Feeder::new(scene.v0_m3(), scene.time.aggregation_from_s),
            update: None,
            height_sum: 0.0,
            windows_done: 0,
            wall_s: 0.0,
        },
    };
    let wall_before = s.wall_s;
    let wall = || wall_before + started.elapsed().as_secs_f64();
    if s.windows_done == 0 {
        for t in scene.warm_up_checkpoints_s() {
            if s.micro.time_s() < t {
                s.micro.warm_up(t).context("warming up")?;
                s.wall_s = wall();
                if let Some(c) = &ckpt {
                    c.write(&s);
                }
            }
        }
        s.micro
            .warm_up(scene.time.statistics_from_s)
            .context("warming up")?;
    }
    let windows = scene.windows();
    for k in s.windows_done..windows {
        let w = s
            .micro
            .run_window(k, scene.window_start_s(k + 1), false)
            .with_context(|| format!("window {k}"))?;
        s.height_sum += w.mean_bed_height_m;
        s.update = Some(s.feeder.window(&w).0);
        s.windows_done = k + 1;
        if scene.checkpoint_after_window(k) {
            s.wall_s = wall();
            if let Some(c) = &ckpt {
                c.write(&s);
            }
        }
    }
    let height_sum = s.height_sum;
    let u = s
        .update
        .clone()
        .context("the scene has no statistics window")?;
    let counts = &scene.particles.initial_counts;
    Ok(Row {
        scene: scene.scene.name.clone(),
        n0: counts.iter().sum(),
        classes: counts.iter().filter(|&&n| n > 0).count(),
        criterion: criterion_of(&scene.scene.name),
        solids_volume_m3: scene.solids_volume_m3(),
        statistics_from_s: scene.time.statistics_from_s,
        end_s: scene.time.end_s,
        windows,
        collisions: u.collisions,
        eta_ml_per_s: u.eta_per_s,
        eta_ml_lo: u.eta_ci95.lo,
        eta_ml_hi: u.eta_ci95.hi,
        eta_batch_lo: u.eta_batch_ci95.lo,
        eta_batch_hi: u.eta_batch_ci95.hi,
        eta_ls_per_s: u.eta_ls_per_s,
        eta_ls_rel_err: u.eta_ls_rel_err,
        mean_bed_height_m: height_sum / windows.max(1) as f64,
        wall_s: wall(),
    })
}

/// Runs one scene (resuming from its checkpoint with `--resume`), writes
/// its row where the table's rows go, and removes its checkpoint.
fn measure_and_forget(source: &SceneSource, args: &TableArgs) -> Result<Row> {
    let row = measure(source, args)?;
    if args.rows_only {
        jobs::write_row(&args.out, &row)?;
    }
    SceneCheckpoint::new(&args.out, source, args).remove();
    Ok(row)
}

fn read_rows(path: &Path) -> Result<Vec<Row>> {
    let f = File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut rows = Vec::new();
    for (k, line) in BufReader::new(f).lines().enumerate() {
        let line = line.with_context(|| format!("reading {}", path.display()))?;
        if k == 0 {
            if line != HEADER {
                bail!(
                    "{}: not a table written by `coupler table` (its first line is not the header); remove it or drop --resume",
                    path.display()
                );
            }
            continue;
        }
        if !line.trim().is_empty() {
            rows.push(Row::parse(&line, path, k + 1)?);
        }
    }
    Ok(rows)
}

pub fn table(args: TableArgs) -> Result<()> {
    if args.scenes.is_empty() {
        bail!(
            "no scene files given; e.g. `coupler table scenes/pseudo3d-n5000-*.toml --out runs/table`"
        );
    }
    // read every scene first: a typo fails now, not an hour in
    let sources: Vec<SceneSource> = args
        .scenes
        .iter()
        .map(|p| SceneSource::load(Some(p)).map_err(anyhow::Error::from))
        .collect::<Result<_>>()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    if args.rows_only {
        return jobs::run_tasks(&sources, &args);
    }
    let csv = args.out.join("eta-table.csv");
    let mut rows = if args.resume && csv.exists() {
        read_rows(&csv)?
    } else {
        Vec::new()
    };
    let done: BTreeSet<String> = rows.iter().map(|r| r.scene.clone()).collect();
    write_table(&csv, &rows)?;
    let todo: Vec<&SceneSource> = sources
        .iter()
        .filter(|s| !done.contains(&s.scene.scene.name))
        .collect();
    eprintln!(
        "coupler table: {} scenes to run ({} already in {})",
        todo.len(),
        sources.len() - todo.len(),
        csv.display()
    );
    // `jobs` scenes at a time, each on its own thread (a bed's own rayon
    // passes share the pool); rows are written as they finish, and the
    // file is put in the scenes' order at the end
    let next = std::sync::atomic::AtomicUsize::new(0);
    let failed = std::sync::atomic::AtomicBool::new(false);
    let (tx, rx) = std::sync::mpsc::channel::<(usize, Result<Row>)>();
    let mut first_error = None;
    std::thread::scope(|scope| {
        for _ in 0..args.jobs.max(1).min(todo.len().max(1)) {
            let tx = tx.clone();
            let (next, failed, todo, args) = (&next, &failed, &todo, &args);
            scope.spawn(move || {
                loop {
                    let k = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                    if k >= todo.len() || failed.load(std::sync::atomic::Ordering::SeqCst) {
                        break;
                    }
                    eprintln!("[{}/{}] {} ...", k + 1, todo.len(), todo[k].display_name());
                    let row =
                        measure_and_forget(todo[k], args).with_context(|| todo[k].display_name());
                    if row.is_err() {
                        failed.store(true, std::sync::atomic::Ordering::SeqCst);
                    }
                    if tx.send((k, row)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        for (k, row) in rx {
            let row = match row {
                Ok(row) => row,
                Err(e) => {
                    first_error.get_or_insert(e);
                    continue;
                }
            };
            eprintln!(
                "    {}: η = {:.2} 1/s (Poisson [{:.2}, {:.2}], batch means [{:.2}, {:.2}]), least squares {:.2} (rel. error {:.3}); {} collisions, {:.0} s",
                todo[k].scene.scene.name,
                row.eta_ml_per_s,
                row.eta_ml_lo,
                row.eta_ml_hi,
                row.eta_batch_lo,
                row.eta_batch_hi,
                row.eta_ls_per_s,
                row.eta_ls_rel_err,
                row.collisions,
                row.wall_s
            );
            rows.push(row);
            if let Err(e) = write_table(&csv, &rows) {
                first_error.get_or_insert(e);
                failed.store(true, std::sync::atomic::Ordering::SeqCst);
            }
        }
    });
    if let Some(e) = first_error {
        return Err(e);
    }
    finish(&args.out, &sources, rows)
}

/// Writes the table `rows` to `csv` whole: under a temporary name, synced,
/// then renamed over it, so that a crash leaves the old table or the new
/// one, never a cut one, and nothing keeps a handle on a file that
/// someone else may replace (an editor, a `git checkout` of it: rows
/// appended through an old handle went to a deleted file).
fn write_table(csv: &Path, rows: &[Row]) -> Result<()> {
    let mut text = format!("{HEADER}\n");
    for r in rows {
        text.push_str(&r.csv());
        text.push('\n');
    }
    let tmp = csv.with_extension("csv.tmp");
    let written = File::create(&tmp)
        .and_then(|mut f| f.write_all(text.as_bytes()).and_then(|()| f.sync_all()))
        .and_then(|()| std::fs::rename(&tmp, csv));
    written.with_context(|| format!("writing {}", csv.display()))
}

/// The finished table (DIR/eta-table.csv, rows in the scenes' order) and
/// its figures.
pub fn finish(out: &Path, sources: &[SceneSource], mut rows: Vec<Row>) -> Result<()> {
    let csv = out.join("eta-table.csv");
    // the finished table in the order the scenes were given
    let order: Vec<&str> = sources
        .iter()
        .map(|s| s.scene.scene.name.as_str())
        .collect();
    rows.sort_by_key(|r| {
        order
            .iter()
            .position(|n| *n == r.scene)
            .unwrap_or(usize::MAX)
    });
    write_table(&csv, &rows)?;
    // each row's bed (for the figures' panels) and flow step; rows of
    // packed beds are counted, but not a shear collision rate
    let scenes: BTreeMap<&str, &schemas::scene::Scene> = sources
        .iter()
        .map(|s| (s.scene.scene.name.as_str(), &s.scene))
        .collect();
    let beds: BTreeMap<String, &'static str> = scenes
        .iter()
        .map(|(name, scene)| (name.to_string(), bed_label(scene.scene.model)))
        .collect();
    let mut plotted = Vec::new();
    for r in &rows {
        let dt = scenes
            .get(r.scene.as_str())
            .and_then(|s| s.bed.as_ref())
            .map(|b| b.flow_step_s);
        match dt.and_then(|dt| {
            crate::commands::enduring_contacts::warning_if(r.collisions_per_particle_step(dt))
        }) {
            Some(warning) => eprintln!(
                "coupler table: warning: {}: {warning}; the row is left out of the figures.",
                r.scene
            ),
            None => plotted.push(r.clone()),
        }
    }
    println!("{}", csv.display());
    if plotted.is_empty() {
        // an η axis over no rows has no range (plotters would search it
        // for ticks without end): say so instead
        eprintln!(
            "coupler table: no row to draw (every row is left out above): the figures are not drawn"
        );
        return Ok(());
    }
    let svg = out.join("eta-vs-classes.svg");
    plot_vs_classes(&plotted, &beds, &svg)?;
    let svg2 = out.join("eta-vs-volume.svg");
    plot_vs_volume(&plotted, &svg2)?;
    println!("{}", svg.display());
    println!("{}", svg2.display());
    Ok(())
}

/// Ten distinguishable colours (the tab10 palette): the study's table has
/// nine criteria (four, and the shifted-volume series), each its own.
const COLOURS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
];

fn criteria(rows: &[Row]) -> Vec<String> {
    let set: BTreeSet<&str> = rows.iter().map(|r| r.criterion.as_str()).collect();
    set.into_iter().map(String::from).collect()
}

/// The η axis over `rows`, padded by 8 %; (0, 1) for no rows.
fn eta_range(rows: &[&Row]) -> (f64, f64) {
    if rows.is_empty() {
        return (0.0, 1.0);
    }
    let lo = rows
        .iter()
        .map(|r| r.eta_batch_lo.min(r.eta_ml_lo))
        .fold(f64::INFINITY, f64::min);
    let hi = rows
        .iter()
        .map(|r| r.eta_batch_hi.max(r.eta_ml_hi))
        .fold(0.0, f64::max);
    let pad = 0.08 * (hi - lo).max(1e-9 * hi.abs().max(1.0));
    ((lo - pad).max(0.0), hi + pad)
}

/// The bed a scene's model runs, as the figures' panels name it.
pub fn bed_label(model: MicroModel) -> &'static str {
    match model {
        MicroModel::Bed3d => "3D bed",
        MicroModel::Pseudo3dBed => "pseudo-3D",
        MicroModel::WellMixed => "well-mixed",
    }
}

/// η (ML, batch-means bars) against the number of classes: a panel per bed
/// (`beds`: scene name → bed) and N0, a line per criterion [the study's
/// figure].
fn plot_vs_classes(rows: &[Row], beds: &BTreeMap<String, &'static str>, path: &Path) -> Result<()> {
    crate::commands::report::font()?;
    let bed_of = |r: &Row| beds.get(&r.scene).copied().unwrap_or("");
    let n0s: BTreeSet<(&str, u64)> = rows.iter().map(|r| (bed_of(r), r.n0)).collect();
    let panels = n0s.len().max(1);
    let crits = criteria(rows);
    let width = 420 * panels as u32;
    let key_h = key_height(crits.len(), width);
    let root = SVGBackend::new(path, (width, 400 + key_h)).into_drawing_area();
    root.fill(&WHITE)?;
    let (plots, key) = root.split_vertically(400);
    let areas = plots.split_evenly((1, panels));
    for (area, (bed, n0)) in areas.iter().zip(&n0s) {
        let mine: Vec<&Row> = rows
            .iter()
            .filter(|r| r.n0 == *n0 && bed_of(r) == *bed)
            .collect();
        let (lo, hi) = eta_range(&mine);
        let (cmin, cmax) = mine.iter().fold((usize::MAX, 0), |a, r| {
            (a.0.min(r.classes), a.1.max(r.classes))
        });
        let mut chart = ChartBuilder::on(area)
            .caption(format!("{bed}, N0 = {n0}"), ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d((cmin as f64 - 1.0)..(cmax as f64 + 1.0), lo..hi)?;
        chart
            .configure_mesh()
            .light_line_style(RGBColor(238, 238, 238))
            .x_desc("number of classes I")
            .y_desc("η (1/s)")
            .draw()?;
        for (c, crit) in crits.iter().enumerate() {
            let colour = COLOURS[c % COLOURS.len()];
            let mut pts: Vec<&Row> = mine
                .iter()
                .copied()
                .filter(|r| &r.criterion == crit)
                .collect();
            pts.sort_by_key(|r| r.classes);
            if pts.is_empty() {
                continue;
            }
            // a small offset per criterion keeps the bars apart
            let dx = (c as f64 - 0.5 * (crits.len() as f64 - 1.0)) * 0.12;
            chart.draw_series(LineSeries::new(
                pts.iter().map(|r| (r.classes as f64 + dx, r.eta_ml_per_s)),
                colour.stroke_width(2),
            ))?;
            chart.draw_series(pts.iter().map(|r| {
                ErrorBar::new_vertical(
                    r.classes as f64 + dx,
                    r.eta_batch_lo,
                    r.eta_ml_per_s,
                    r.eta_batch_hi,
                    colour.filled(),
                    6,
                )
            }))?;
        }
    }
    draw_key(&key, &crits, Swatch::Line)?;
    root.present()?;
    Ok(())
}

/// How a criterion is marked in the key: by its line (η against classes)
/// or its point (η against volume).
#[derive(Clone, Copy)]
enum Swatch {
    Line,
    Point,
}

/// One key entry's width, px: a swatch and the longest criterion name.
const KEY_ENTRY_PX: u32 = 210;

/// The height of the key strip below a figure `width` px wide.
fn key_height(entries: usize, width: u32) -> u32 {
    let per_row = (width.saturating_sub(20) / KEY_ENTRY_PX).max(1) as usize;
    16 + 20 * entries.div_ceil(per_row) as u32
}

/// The criteria's key, in a strip of its own below the panels so that it
/// covers no data (inside a panel it hid the shifted series' points).
fn draw_key(
    area: &DrawingArea<SVGBackend, plotters::coord::Shift>,
    crits: &[String],
    swatch: Swatch,
) -> Result<()> {
    let (width, _) = area.dim_in_pixel();
    let per_row = (width.saturating_sub(20) / KEY_ENTRY_PX).max(1) as usize;
    let font = ("sans-serif", 13).into_font();
    for (c, crit) in crits.iter().enumerate() {
        let colour = COLOURS[c % COLOURS.len()];
        let x = 20 + (c % per_row) as i32 * KEY_ENTRY_PX as i32;
        let y = 10 + (c / per_row) as i32 * 20;
        match swatch {
            Swatch::Line => area.draw(&PathElement::new(
                vec![(x, y), (x + 22, y)],
                colour.stroke_width(2),
            ))?,
            Swatch::Point => area.draw(&Circle::new((x + 11, y), 4, colour.filled()))?,
        }
        area.draw(&Text::new(crit.clone(), (x + 28, y - 7), font.clone()))?;
    }
    Ok(())
}

/// The marks that tell the N0 of a row apart in η against volume, when
/// the rows hold more than one N0 (a hollow shape around each point).
#[derive(Clone, Copy)]
enum N0Mark {
    Ring,
    Triangle,
    Square,
    Cross,
}

const N0_MARKS: [N0Mark; 4] = [
    N0Mark::Ring,
    N0Mark::Triangle,
    N0Mark::Square,
    N0Mark::Cross,
];

impl N0Mark {
    /// The mark's outline, pixel offsets from its centre (one path each,
    /// hollow, so the criterion's coloured point shows through).
    fn outline(self) -> Vec<(i32, i32)> {
        match self {
            N0Mark::Ring => (0..=20)
                .map(|k| {
                    let a = std::f64::consts::TAU * k as f64 / 20.0;
                    (
                        (7.0 * a.cos()).round() as i32,
                        (7.0 * a.sin()).round() as i32,
                    )
                })
                .collect(),
            N0Mark::Triangle => vec![(0, -9), (8, 5), (-8, 5), (0, -9)],
            N0Mark::Square => vec![(-6, -6), (6, -6), (6, 6), (-6, 6), (-6, -6)],
            N0Mark::Cross => vec![(-6, -6), (6, 6), (0, 0), (6, -6), (-6, 6)],
        }
    }
}

/// η against the particles' total volume, coloured by criterion; with rows
/// of several N0, each N0 marked by its own shape (keyed below).
fn plot_vs_volume(rows: &[Row], path: &Path) -> Result<()> {
    crate::commands::report::font()?;
    let crits = criteria(rows);
    let n0s: Vec<u64> = rows
        .iter()
        .map(|r| r.n0)
        .collect::<BTreeSet<u64>>()
        .into_iter()
        .collect();
    let marked = n0s.len() > 1;
    let n0_key_h = if marked { 24 } else { 0 };
    let key_h = key_height(crits.len(), 560) + n0_key_h;
    let root = SVGBackend::new(path, (560, 420 + key_h)).into_drawing_area();
    root.fill(&WHITE)?;
    let (plot, key) = root.split_vertically(420);
    let all: Vec<&Row> = rows.iter().collect();
    let (lo, hi) = eta_range(&all);
    let vmax = rows
        .iter()
        .map(|r| r.solids_volume_m3 * 1e6)
        .fold(0.0, f64::max);
    let mut chart = ChartBuilder::on(&plot)
        .caption("η against the particles' total volume", ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..vmax * 1.1 + 1e-12, lo..hi)?;
    chart
        .configure_mesh()
        .light_line_style(RGBColor(238, 238, 238))
        .x_desc("total particle volume (cm³)")
        .y_desc("η (1/s)")
        .draw()?;
    for (c, crit) in crits.iter().enumerate() {
        let colour = COLOURS[c % COLOURS.len()];
        let pts: Vec<&Row> = rows.iter().filter(|r| &r.criterion == crit).collect();
        chart.draw_series(pts.iter().map(|r| {
            ErrorBar::new_vertical(
                r.solids_volume_m3 * 1e6,
                r.eta_batch_lo,
                r.eta_ml_per_s,
                r.eta_batch_hi,
                colour.filled(),
                6,
            )
        }))?;
    }
    if marked {
        for (k, n0) in n0s.iter().enumerate() {
            let pts: Vec<(f64, f64)> = rows
                .iter()
                .filter(|r| r.n0 == *n0)
                .map(|r| (r.solids_volume_m3 * 1e6, r.eta_ml_per_s))
                .collect();
            let mark = N0_MARKS[k % N0_MARKS.len()];
            chart.draw_series(pts.iter().map(|&p| {
                EmptyElement::at(p) + PathElement::new(mark.outline(), BLACK.stroke_width(1))
            }))?;
        }
    }
    let (key_crits, key_n0) = key.split_vertically(key_h - n0_key_h);
    draw_key(&key_crits, &crits, Swatch::Point)?;
    if marked {
        let font = ("sans-serif", 13).into_font();
        for (k, n0) in n0s.iter().enumerate() {
            let x = 20 + k as i32 * 130;
            let mark = N0_MARKS[k % N0_MARKS.len()].outline();
            key_n0.draw(
                &(EmptyElement::at((x + 11, 8)) + PathElement::new(mark, BLACK.stroke_width(1))),
            )?;
            key_n0.draw(&Text::new(format!("N0 = {n0}"), (x + 28, 1), font.clone()))?;
        }
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::commands::enduring_contacts::ENDURING_CONTACTS;

    /// With no rows the η axis still has a finite range (an infinite one
    /// kept plotters' tick search running without end).
    #[test]
    fn the_eta_axis_of_no_rows_is_finite() {
        let (lo, hi) = eta_range(&[]);
        assert!(lo.is_finite() && hi.is_finite() && lo < hi, "{lo} {hi}");
    }

    #[test]
    fn criteria_come_from_the_study_names() {
        assert_eq!(
            criterion_of("pseudo3d-n15000-i10-equal-volume"),
            "equal-volume"
        );
        assert_eq!(criterion_of("pseudo3d-n5000-i14-lognormal"), "lognormal");
        assert_eq!(criterion_of("pseudo3d-mini"), "pseudo3d-mini");
        assert_eq!(criterion_of("bed3d-n15000-i5-equal-volume"), "equal-volume");
        assert_eq!(bed_label(MicroModel::Bed3d), "3D bed");
        assert_eq!(bed_label(MicroModel::Pseudo3dBed), "pseudo-3D");
    }

    #[test]
    fn rows_survive_the_csv() {
        let r = Row {
            scene: "pseudo3d-n5000-i5-equal-volume".into(),
            n0: 5000,
            classes: 5,
            criterion: "equal-volume".into(),
            solids_volume_m3: 1.2345678901234567e-5,
            statistics_from_s: 1.0,
            end_s: 2.0,
            windows: 4,
            collisions: 123456,
            eta_ml_per_s: 151.23456789012345,
            eta_ml_lo: 150.0,
            eta_ml_hi: 152.5,
            eta_batch_lo: 140.25,
            eta_batch_hi: 160.75,
            eta_ls_per_s: 149.0,
            eta_ls_rel_err: 0.0625,
            mean_bed_height_m: 0.0725,
            wall_s: 61.5,
        };
        let back = Row::parse(&r.csv(), Path::new("t.csv"), 2).unwrap();
        assert_eq!(back, r);
        // 123456 collisions of 5000 particles over 1e4 steps: fluidized
        assert!((r.collisions_per_particle_step(1e-4) - 2.46912e-3).abs() < 1e-12);
        // the N0 = 15000, I = 15 equal-number bed of the 1-2 s table:
        // 857,824,823 collisions, packed
        let packed = Row {
            n0: 15000,
            collisions: 857_824_823,
            ..r
        };
        assert!(packed.collisions_per_particle_step(1e-4) > 5.0 * ENDURING_CONTACTS);
    }

    fn row(scene: &str, n0: u64, eta: f64) -> Row {
        Row {
            scene: scene.into(),
            n0,
            classes: 5,
            criterion: criterion_of(scene),
            solids_volume_m3: 1e-5 * n0 as f64 / 5000.0,
            statistics_from_s: 5.0,
            end_s: 15.0,
            windows: 10,
            collisions: 1000,
            eta_ml_per_s: eta,
            eta_ml_lo: eta - 1.0,
            eta_ml_hi: eta + 1.0,
            eta_batch_lo: eta - 10.0,
            eta_batch_hi: eta + 10.0,
            eta_ls_per_s: eta,
            eta_ls_rel_err: 0.1,
            mean_bed_height_m: 0.05,
            wall_s: 1.0,
        }
    }

    /// η against volume marks each N0 by a shape of its own, keyed, when
    /// the rows hold more than one N0, and draws no N0 key for one N0.
    #[test]
    fn the_volume_figure_tells_the_n0_apart() {
        let dir = std::env::temp_dir().join(format!("coupler-n0-marks-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let one = dir.join("one.svg");
        let three = dir.join("three.svg");
        let a = row("pseudo3d-n5000-i5-equal-number", 5000, 140.0);
        let b = row("pseudo3d-n10000-i5-equal-number", 10000, 260.0);
        let c = row("pseudo3d-n15000-i5-equal-number", 15000, 400.0);
        plot_vs_volume(std::slice::from_ref(&a), &one).unwrap();
        plot_vs_volume(&[a, b, c], &three).unwrap();
        let one = std::fs::read_to_string(&one).unwrap();
        let three = std::fs::read_to_string(&three).unwrap();
        assert!(!one.contains("N0 = "), "one N0 needs no N0 key");
        for n0 in ["N0 = 5000", "N0 = 10000", "N0 = 15000"] {
            assert!(three.contains(n0), "{n0} missing from the key");
        }
        // three marks on the points and three in the key, each one path of
        // four or more points (axes, ticks and bars are two-point lines)
        let marks = |svg: &str| {
            svg.split("<polyline")
                .skip(1)
                .filter(|e| {
                    let pts = e
                        .split("points=\"")
                        .nth(1)
                        .and_then(|p| p.split('"').next());
                    pts.is_some_and(|p| p.split_whitespace().count() >= 4)
                })
                .count()
        };
        assert_eq!(marks(&one), 0, "one N0 needs no marks");
        assert_eq!(marks(&three), 6, "one mark per row and per key entry");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
