//! `coupler table`: the study's bed-parameter table. Runs each scene's
//! micro side in this process (no bus, no macro solver), fits η to its
//! windows with both estimators, and writes one CSV row per scene as it
//! finishes, then the figures (in `figures`): η against the number of
//! classes, one line per criterion and a panel per N0 (the study's
//! figure), and η against the total particle volume.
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
use schemas::scene::SceneSource;

mod figures;
pub mod jobs;
mod scene_checkpoint;

use figures::bed_label;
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
    pub fn times(&self) -> TableTimes {
        TableTimes {
            statistics_from_s: self.statistics_from_s,
            end_s: self.end_s,
            window_s: self.window_s,
        }
    }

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

/// What a row's numbers depend on besides its scene: the statistics
/// start, the end and the number of windows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowTimes {
    pub statistics_from_s: f64,
    pub end_s: f64,
    pub windows: u32,
}

impl std::fmt::Display for RowTimes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "statistics from {} s, end {} s, {} windows",
            self.statistics_from_s, self.end_s, self.windows
        )
    }
}

/// The table's time options (each `None`: the scene's own).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TableTimes {
    pub statistics_from_s: Option<f64>,
    pub end_s: Option<f64>,
    pub window_s: Option<f64>,
}

impl TableTimes {
    /// The scene with these times, checked: what its row is made with.
    pub fn apply(&self, source: &SceneSource) -> Result<schemas::scene::Scene> {
        let mut scene = source.scene.clone();
        let t = &mut scene.time;
        if let Some(v) = self.statistics_from_s {
            t.statistics_from_s = v;
        }
        if let Some(v) = self.end_s {
            t.end_s = v;
        }
        if let Some(v) = self.window_s {
            t.window_s = v;
        }
        t.aggregation_from_s = t.end_s;
        scene.validate().map_err(|e| {
            anyhow::anyhow!("{} with the table's times: {e}", source.display_name())
        })?;
        Ok(scene)
    }

    /// The times a row of `source` made with these options has.
    pub fn row_times(&self, source: &SceneSource) -> Result<RowTimes> {
        let scene = self.apply(source)?;
        Ok(RowTimes {
            statistics_from_s: scene.time.statistics_from_s,
            end_s: scene.time.end_s,
            windows: scene.windows(),
        })
    }

    /// Refuses `row` (read from `file`) unless it was made with these times.
    pub fn check(&self, row: &Row, source: &SceneSource, file: &Path) -> Result<()> {
        let want = self.row_times(source)?;
        let have = row.times();
        if have != want {
            bail!(
                "{}: the row of {} was made with {have}, and this table asks {want}: give the options it was made with, or remove the row (and the folder's checkpoints) or use another --out",
                file.display(),
                row.scene
            );
        }
        Ok(())
    }
}

/// The scenes once each: a scene file given twice (or two files of one
/// scene text) runs once; two different scenes of one name are refused,
/// since a table keeps one row and one checkpoint per name.
pub fn unique_scenes(sources: Vec<SceneSource>) -> Result<Vec<SceneSource>> {
    let mut kept: Vec<SceneSource> = Vec::with_capacity(sources.len());
    for s in sources {
        match kept
            .iter()
            .find(|k| k.scene.scene.name == s.scene.scene.name)
        {
            Some(k) if k.text == s.text => {
                eprintln!(
                    "coupler table: {} is given twice; it runs once",
                    s.display_name()
                );
            }
            Some(k) => bail!(
                "{} and {} are two scenes named {:?}: a table keeps one row per scene name; rename one (scene.name)",
                k.display_name(),
                s.display_name(),
                s.scene.scene.name
            ),
            None => kept.push(s),
        }
    }
    Ok(kept)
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
    /// Whether the row's collisions are a granular gas's: none in a row
    /// of a table written before they were measured.
    pub kinetics: Option<RowKinetics>,
}

/// A row's bed against kinetic theory, over the statistics windows
/// (micro_dpm::bed::kinetic_state; docs/model.md §2.6).
#[derive(Debug, Clone, PartialEq)]
pub struct RowKinetics {
    /// Mass-weighted granular temperature, m²/s².
    pub granular_temperature_m2_s2: f64,
    /// Solids fraction of a particle's gas cell, over the particles.
    pub solids_fraction: f64,
    /// Particles in jammed cells, left out of the prediction.
    pub jammed_fraction: f64,
    /// Particle–particle collisions per second that Enskog's theory gives.
    pub enskog_collisions_per_s: f64,
    /// [`Verdict`], as written.
    pub verdict: Verdict,
}

/// Whether a row's η is a shear collision rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// Counted and predicted collision rates within a factor
    /// [`THEORY_FACTOR`] of each other, and no chatter.
    Physical,
    /// More than one collision per particle per flow step: enduring
    /// contacts, no shear rate.
    Chatters,
    /// The counted rate more than [`THEORY_FACTOR`] from the prediction.
    OffTheory,
}

/// How far the counted collision rate may part from kinetic theory's
/// before a row says so: the bed is not homogeneous inside a gas cell, and
/// the theory's Maxwellian and equipartition are approximations.
pub const THEORY_FACTOR: f64 = 2.0;

impl Verdict {
    fn name(self) -> &'static str {
        match self {
            Verdict::Physical => "physical",
            Verdict::Chatters => "chatters",
            Verdict::OffTheory => "off-theory",
        }
    }

    fn parse(s: &str) -> Option<Self> {
        [Verdict::Physical, Verdict::Chatters, Verdict::OffTheory]
            .into_iter()
            .find(|v| v.name() == s)
    }

    /// From the collisions per particle per flow step and the counted over
    /// the predicted rate.
    pub fn of(per_particle_step: f64, counted_over_enskog: f64) -> Self {
        if crate::commands::enduring_contacts::warning_if(per_particle_step).is_some() {
            Verdict::Chatters
        } else if !(1.0 / THEORY_FACTOR..=THEORY_FACTOR).contains(&counted_over_enskog) {
            Verdict::OffTheory
        } else {
            Verdict::Physical
        }
    }
}

/// The table's columns before the kinetic ones were measured: such a table
/// is read (its rows without them) and written with the new header.
const LEGACY_HEADER: &str = "scene,n0,classes,criterion,solids_volume_m3,statistics_from_s,end_s,windows,collisions,eta_ml_per_s,eta_ml_lo,eta_ml_hi,eta_batch_lo,eta_batch_hi,eta_ls_per_s,eta_ls_rel_err,mean_bed_height_m,wall_s";
const KINETIC_COLUMNS: &str = "granular_temperature_m2_s2,solids_fraction,jammed_fraction,collisions_per_particle_per_s,enskog_collisions_per_s,counted_over_enskog,verdict";

pub(super) fn header() -> String {
    format!("{LEGACY_HEADER},{KINETIC_COLUMNS}")
}

impl Row {
    /// What the row was made with (see [`RowTimes`]).
    pub fn times(&self) -> RowTimes {
        RowTimes {
            statistics_from_s: self.statistics_from_s,
            end_s: self.end_s,
            windows: self.windows,
        }
    }

    /// Collisions per particle per flow step `dt_s` over the statistics.
    pub fn collisions_per_particle_step(&self, dt_s: f64) -> f64 {
        let steps = (self.end_s - self.statistics_from_s) / dt_s;
        self.collisions as f64 / (self.n0 as f64 * steps.max(1.0))
    }

    /// Collisions per second counted over the statistics.
    pub fn collisions_per_s(&self) -> f64 {
        self.collisions as f64 / (self.end_s - self.statistics_from_s).max(f64::MIN_POSITIVE)
    }

    /// The counted collision rate over the one kinetic theory predicts.
    pub fn counted_over_enskog(&self) -> Option<f64> {
        self.kinetics
            .as_ref()
            .map(|k| self.collisions_per_s() / k.enskog_collisions_per_s)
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
        ) + &match &self.kinetics {
            Some(k) => format!(
                ",{:.6e},{:.6},{:.6},{:.6e},{:.6e},{:.4},{}",
                k.granular_temperature_m2_s2,
                k.solids_fraction,
                k.jammed_fraction,
                self.collisions_per_s() / self.n0 as f64,
                k.enskog_collisions_per_s,
                self.counted_over_enskog().unwrap_or(f64::NAN),
                k.verdict.name()
            ),
            None => ",".repeat(KINETIC_COLUMNS.split(',').count()),
        }
    }

    fn parse(line: &str, file: &Path, number: usize) -> Result<Self> {
        let f: Vec<&str> = line.split(',').collect();
        let (legacy, all) = (
            LEGACY_HEADER.split(',').count(),
            header().split(',').count(),
        );
        if f.len() != legacy && f.len() != all {
            bail!(
                "{} line {number}: {} fields, expected {all} ({}); remove the file or drop --resume",
                file.display(),
                f.len(),
                header()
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
            kinetics: if f.len() == legacy || f[legacy..].iter().all(|v| v.is_empty()) {
                None
            } else {
                Some(RowKinetics {
                    granular_temperature_m2_s2: num(legacy)?,
                    solids_fraction: num(legacy + 1)?,
                    jammed_fraction: num(legacy + 2)?,
                    enskog_collisions_per_s: num(legacy + 4)?,
                    verdict: Verdict::parse(f[legacy + 6]).with_context(|| {
                        format!(
                            "{} line {number}: verdict {:?} is none of physical, chatters, off-theory",
                            file.display(),
                            f[legacy + 6]
                        )
                    })?,
                })
            },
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
    let scene = args.times().apply(source)?;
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
            kinetics: Default::default(),
            windows_done: 0,
            wall_s: 0.0,
        },
    };
    let wall_before = s.wall_s;
    let wall = || wall_before + started.elapsed().as_secs_f64();
    if let Some(c) = &ckpt {
        c.begin(s.micro.time_s(), s.wall_s);
    }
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
        let at_start = s.micro.time_s() < scene.time.statistics_from_s;
        s.micro
            .warm_up(scene.time.statistics_from_s)
            .context("warming up")?;
        // the statistics' start is a boundary too, whatever the interval:
        // a table of short windows that cross no whole interval (from 1 s
        // to 2 s by 0.25 s) would otherwise never checkpoint
        if at_start && scene.time.checkpoint_every_s > 0.0 {
            s.wall_s = wall();
            if let Some(c) = &ckpt {
                c.write(&s);
            }
        }
    }
    let windows = scene.windows();
    for k in s.windows_done..windows {
        let w = s
            .micro
            .run_window(k, scene.window_start_s(k + 1), false)
            .with_context(|| format!("window {k}"))?;
        s.height_sum += w.mean_bed_height_m;
        if let Some(k) = s.micro.bed_mut().and_then(|b| b.window_kinetics()) {
            s.kinetics.add(&k);
        }
        s.update = Some(s.feeder.window(&w).0);
        s.windows_done = k + 1;
        if scene.checkpoint_after_window(k) {
            s.wall_s = wall();
            if let Some(c) = &ckpt {
                c.write(&s);
            }
        }
        // a run without checkpoints (`coupler accuracy`'s) says its
        // progress every tenth of its windows, not nothing for minutes
        if ckpt.is_none() && (k + 1) * 10 / windows > k * 10 / windows {
            eprintln!(
                "    {}: t = {:.2} of {} s, {} of {windows} windows ({:.0} s of wall time so far)",
                scene.scene.name,
                s.micro.time_s(),
                scene.time.end_s,
                k + 1,
                wall()
            );
        }
    }
    let height_sum = s.height_sum;
    let u = s
        .update
        .clone()
        .context("the scene has no statistics window")?;
    let counts = &scene.particles.initial_counts;
    let mut row = Row {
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
        kinetics: None,
    };
    // a bed's kinetic state (a well-mixed scene has none)
    if let (Some(k), Some(bed)) = (s.kinetics.mean(), scene.bed.as_ref()) {
        let per_step = row.collisions_per_particle_step(bed.flow_step_s);
        let ratio = row.collisions_per_s() / k.enskog_collisions_per_s;
        row.kinetics = Some(RowKinetics {
            granular_temperature_m2_s2: k.theta_m2_s2,
            solids_fraction: k.solids_fraction,
            jammed_fraction: k.jammed_fraction,
            enskog_collisions_per_s: k.enskog_collisions_per_s,
            verdict: Verdict::of(per_step, ratio),
        });
    }
    Ok(row)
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
            if line != header() && line != LEGACY_HEADER {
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
    let sources = unique_scenes(sources)?;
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
    // a kept row must be what this table would make of its scene
    for r in &rows {
        if let Some(s) = sources.iter().find(|s| s.scene.scene.name == r.scene) {
            args.times().check(r, s, &csv)?;
        }
    }
    let done: BTreeSet<String> = rows.iter().map(|r| r.scene.clone()).collect();
    write_table(&csv, &rows)?;
    let todo: Vec<&SceneSource> = sources
        .iter()
        .filter(|s| !done.contains(&s.scene.scene.name))
        .collect();
    eprintln!(
        "coupler table: {} scene{} to run ({} already in {})",
        todo.len(),
        if todo.len() == 1 { "" } else { "s" },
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
                "    {}: η = {:.2} 1/s (Poisson [{:.2}, {:.2}], batch means [{:.2}, {:.2}]), least squares {:.2} (relative residual {:.3}); {} collisions, {:.0} s",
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
    let mut text = format!("{}\n", header());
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
    figures::plot_vs_classes(&plotted, &beds, &svg)?;
    let svg2 = out.join("eta-vs-volume.svg");
    figures::plot_vs_volume(&plotted, &beds, &svg2)?;
    println!("{}", svg.display());
    println!("{}", svg2.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::commands::enduring_contacts::ENDURING_CONTACTS;
    use schemas::scene::MicroModel;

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
            kinetics: None,
        };
        let back = Row::parse(&r.csv(), Path::new("t.csv"), 2).unwrap();
        assert_eq!(back, r);
        // a row of a table written before the kinetic columns: read alike
        let old = r.csv()[..r.csv().len() - KINETIC_COLUMNS.split(',').count()].to_owned();
        assert_eq!(Row::parse(&old, Path::new("t.csv"), 2).unwrap(), r);
        // and one with them: 123456 collisions over 1 s against 1.234e5
        // predicted, a factor 1.0005
        let measured = Row {
            kinetics: Some(RowKinetics {
                granular_temperature_m2_s2: 1.5e-2,
                solids_fraction: 0.3125,
                jammed_fraction: 0.0625,
                enskog_collisions_per_s: 1.234e5,
                verdict: Verdict::Physical,
            }),
            ..r.clone()
        };
        let back = Row::parse(&measured.csv(), Path::new("t.csv"), 2).unwrap();
        assert_eq!(back, measured);
        assert!(
            measured.csv().ends_with(",1.0005,physical"),
            "{}",
            measured.csv()
        );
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

    /// Chatter first, then a counted rate more than a factor 2 from the
    /// prediction either way; a factor 2 itself is still physical.
    #[test]
    fn a_row_says_whether_it_is_physical() {
        let fluid = 0.5 * ENDURING_CONTACTS;
        assert_eq!(Verdict::of(fluid, 1.0), Verdict::Physical);
        assert_eq!(Verdict::of(fluid, THEORY_FACTOR), Verdict::Physical);
        assert_eq!(Verdict::of(fluid, 1.0 / THEORY_FACTOR), Verdict::Physical);
        assert_eq!(Verdict::of(fluid, 2.01), Verdict::OffTheory);
        assert_eq!(Verdict::of(fluid, 0.49), Verdict::OffTheory);
        assert_eq!(Verdict::of(fluid, f64::NAN), Verdict::OffTheory);
        assert_eq!(Verdict::of(2.0 * ENDURING_CONTACTS, 1.0), Verdict::Chatters);
    }
}
