use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use schemas::scene::SceneSource;

mod commands;

use commands::{accuracy, bench, info, live, play, policies, refeed, report, table};

#[derive(Parser)]
#[command(
    name = "coupler",
    version = schemas::VERSION,
    about = "Fits η and K0 online, feeds the PBE, records every message to MCAP"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run micro-dpm, coupler and macro-pbe together and record to DIR/run.mcap.
    Live(LiveOptions),
    /// Write an HTML report with SVG figures of a recording.
    Report {
        /// A recording, or a run's folder (its segments as one recording).
        recording: PathBuf,
        /// Output directory (index.html and the figures) [default: `report`
        /// inside a run's folder, or beside a recording file].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Also show the class-number distributions at these times, s
        /// (comma separated; the nearest window ends).
        #[arg(long, value_delimiter = ',')]
        at: Vec<f64>,
    },
    /// Channels, message counts, time range, scene and versions of a recording.
    Info {
        /// A recording, or a run's folder (its segments as one recording).
        recording: PathBuf,
    },
    /// Rewrite what survives of a recording whose writer was killed as a
    /// finished file (a run's folder: every segment, into a new folder).
    Recover {
        /// The killed run's recording, or its folder (every segment).
        recording: PathBuf,
        /// The finished copy (default: RECORDING with `.recovered.mcap`;
        /// for a folder, DIR-recovered).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Print the differences of two recordings (say, a live run and its replay).
    Compare {
        /// The first recording (or run folder).
        a: PathBuf,
        /// The second recording (or run folder), compared with the first.
        b: PathBuf,
        /// Output directory of the plot (compare.svg).
        #[arg(long, default_value = "runs/compare")]
        out: PathBuf,
    },
    /// Publish a recording back onto the bus (as its micro side and coupler)
    /// for an unchanged `macro-pbe run` to consume as if live.
    Play {
        /// A recording, or a run's folder (its segments in order).
        recording: PathBuf,
        /// Run id the macro side is started with.
        #[arg(long)]
        run_id: String,
        /// Playback speed: simulated seconds per wall second.
        #[arg(long, default_value_t = 1.0)]
        rate: f64,
        /// Seek: pace the playback from this sim time, s (the updates
        /// before it go out at once, since a PBE run cannot begin midway).
        #[arg(long)]
        start: Option<f64>,
        /// Stop after the kernel update ending at or before this sim time, s.
        #[arg(long)]
        end: Option<f64>,
        /// Fail unless the macro side's snapshots equal the recorded ones bit for bit.
        #[arg(long)]
        expect_identical: bool,
    },
    /// The study's η table: run each scene's micro side, fit η (both
    /// estimators), write DIR/eta-table.csv and figures of η against the
    /// number of classes and the total particle volume.
    Table {
        /// Scene files, e.g. scenes/pseudo3d-n5000-*.toml.
        scenes: Vec<PathBuf>,
        /// Output folder (eta-table.csv, the figures, checkpoints/).
        #[arg(long, default_value = "runs/table")]
        out: PathBuf,
        /// Statistics start, s (default: each scene's own; the study: 5).
        #[arg(long)]
        statistics_from: Option<f64>,
        /// End of each run, s (default: each scene's own; the study: 15).
        #[arg(long)]
        end: Option<f64>,
        /// Window length, s (default: each scene's own).
        #[arg(long)]
        window: Option<f64>,
        /// Keep the rows already in DIR/eta-table.csv, go on with a scene
        /// from its checkpoint (DIR/checkpoints/<scene>.ckpt), run the rest.
        #[arg(long)]
        resume: bool,
        /// Scenes run at once (each also uses the thread pool for its
        /// parallel passes).
        #[arg(long, default_value_t = 1)]
        jobs: usize,
        /// Write a job array instead of running: one task per scene (a
        /// Slurm array script DIR/jobs.sbatch, or GNU parallel commands
        /// DIR/jobs.txt); then `--merge DIR`.
        #[arg(long, value_name = "KIND")]
        emit_jobs: Option<table::jobs::JobKind>,
        /// A job array's task: write each scene's row to DIR/rows/ only.
        #[arg(long)]
        rows_only: bool,
        /// Join the rows of a job array in DIR into DIR/eta-table.csv and draw the figures.
        #[arg(long, value_name = "DIR", conflicts_with_all = ["scenes", "emit_jobs", "rows_only"])]
        merge: Option<PathBuf>,
    },
    /// Speed against accuracy of the micro side: a long reference run of a
    /// bed scene, then its variants (scene keys changed), each timed and
    /// its η compared with the reference; DIR/accuracy.json and accuracy.svg.
    Accuracy {
        /// The bed scene file (TOML) whose variants are timed.
        #[arg(required_unless_present = "chart_from")]
        scene: Option<PathBuf>,
        /// Output folder (accuracy.json, accuracy.svg).
        #[arg(long, default_value = "runs/accuracy")]
        out: PathBuf,
        /// End of the reference run, s.
        #[arg(long, required_unless_present = "chart_from")]
        reference_end: Option<f64>,
        /// End of the variants (unless one sets time.end_s), s; default the scene's.
        #[arg(long)]
        end: Option<f64>,
        /// Statistics start of every run, s (default: the scene's).
        #[arg(long)]
        statistics_from: Option<f64>,
        /// Window length of every run, s (default: the scene's).
        #[arg(long)]
        window: Option<f64>,
        /// A variant: space-separated scene edits key=value (key= removes the
        /// key), e.g. "bed.flow_step_s=5e-5"; repeat for more.
        #[arg(long = "variant")]
        variants: Vec<String>,
        /// Draw accuracy.svg again from an accuracy.json (into --out)
        /// instead of running anything.
        #[arg(long, value_name = "JSON", conflicts_with_all = ["scene", "variants"])]
        chart_from: Option<PathBuf>,
    },
    /// What stopping the micro side early costs: each RUN's PBE against the
    /// DPM of FULL (the same scene under `micro_policy = "full"`) at chosen
    /// times, by the micro side's work (the events it simulated);
    /// DIR/policies.json and policies.svg.
    Policies {
        /// The run of the scene under `full` (a recording or a run's folder).
        full: PathBuf,
        /// Runs of the same scene under other policies or tolerances.
        runs: Vec<PathBuf>,
        /// Times to compare at, s (window ends; comma separated).
        #[arg(long, value_delimiter = ',', required = true)]
        at: Vec<f64>,
        /// Output folder (policies.json, policies.svg).
        #[arg(long, default_value = "runs/policies")]
        out: PathBuf,
    },
    /// A recorded run's PBE fed again in hindsight under other kernel
    /// settings: each feed is what `coupler live` with the scene's
    /// `coupler.collision_kernel` and `coupler.k0_size` so would feed and
    /// integrate (the micro side under `full` never hears the kernel), held
    /// against the DPM each window; DIR/refeed.json and refeed.svg.
    Refeed {
        /// A run recorded under `micro_policy = "full"` (a recording or a
        /// run's folder).
        recording: PathBuf,
        /// KERNEL:EFFICIENCY, e.g. shear:per-pair (kernel shear, power or
        /// auto; efficiency constant, power-law, per-pair or auto).
        #[arg(long = "feed", required = true)]
        feeds: Vec<String>,
        /// Runs of the same scene with other seeds: each one's DPM against
        /// this run's, the seed-to-seed yardstick.
        #[arg(long = "seed-runs", num_args = 1..)]
        seed_runs: Vec<PathBuf>,
        /// Times to print, s (window ends; comma separated; default: the
        /// ends nearest a third and two thirds of the run, and its end).
        #[arg(long, value_delimiter = ',')]
        at: Option<Vec<f64>>,
        /// Output folder (refeed.json, refeed.svg).
        #[arg(long, default_value = "runs/refeed")]
        out: PathBuf,
    },
    /// Measure the online estimators: wall time of one window at the
    /// study's scale and beyond (1e7–1e9 collisions, 1e2–1e4 class pairs,
    /// 0–1e6 aggregations per window).
    BenchEstimators {
        /// Repeats per row (the median is printed).
        #[arg(long, default_value_t = 5)]
        repeats: u32,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
        /// Only the rows with this many classes (14, 44 or 140: 105, 990
        /// or 9870 class pairs).
        #[arg(long)]
        classes: Option<u32>,
    },
    /// Measure the recorder: messages per second through the MCAP file sink.
    BenchRecorder {
        /// Stats windows to write.
        #[arg(long, default_value_t = 20000)]
        messages: u32,
        /// Keep the file written here [default: a temporary file, removed].
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

/// `coupler live`'s options (see [`LiveOptions::into_args`]).
#[derive(clap::Args)]
struct LiveOptions {
    /// Scene file (TOML); the embedded quickstart when omitted.
    scene: Option<PathBuf>,
    /// Output folder [default: a fresh runs/<scene>-<UTC time>, linked as runs/latest].
    /// An existing DIR/run.mcap is refused unless --force.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Replace an existing DIR/run.mcap (never one that a running run is writing).
    #[arg(long)]
    force: bool,
    /// Run id (service-name prefix); a fresh one when omitted.
    #[arg(long)]
    run_id: Option<String>,
    /// Connect to micro-dpm and macro-pbe started by hand with the same --run-id.
    #[arg(long)]
    attach: bool,
    /// Go on with the killed or interrupted run in DIR from its last
    /// complete checkpoint, with the scene DIR holds (no SCENE, --out or --force).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["scene", "out", "force"])]
    resume: Option<PathBuf>,
    /// Go on in a new segment (run.1.mcap, …) after this many MB of
    /// messages (uncompressed) in the current one.
    #[arg(long, value_name = "MB")]
    split_size: Option<f64>,
    /// Go on in a new segment every this much simulated time, s: segments
    /// hold whole spans from multiples of it, each message in the span its
    /// simulated time falls in.
    #[arg(long, value_name = "S")]
    split_duration: Option<f64>,
    /// Print nothing but errors: no progress bar, no closing summary
    /// (η, K0, the recording's path, what to run next).
    #[arg(long, short)]
    quiet: bool,
    /// How long the micro side runs, over the scene's
    /// `coupler.micro_policy`: `full` (to the end), `until-converged`
    /// (until η and K0 are known within --converged-within; the macro
    /// side then goes on alone) or `bursts` (paused there, then run for
    /// `coupler.burst_windows` every `coupler.burst_every_s`). Written
    /// into the run's scene.toml.
    #[arg(long, value_name = "POLICY", conflicts_with = "resume")]
    micro_policy: Option<String>,
    /// The relative half-width every estimate's 95 % interval must be
    /// within under `until-converged` and `bursts` (0.1: ±10 %), over the scene's
    /// `coupler.converged_within`.
    #[arg(long, value_name = "FRACTION", conflicts_with = "resume")]
    converged_within: Option<f64>,
}

impl LiveOptions {
    /// The options checked (each refusal names its flag) and made into the
    /// run's arguments: the scene (the run folder's when resuming) with the
    /// command line's `[coupler]` keys written in, and a fresh run id.
    fn into_args(self) -> Result<live::LiveArgs> {
        let LiveOptions {
            scene,
            out,
            force,
            run_id,
            attach,
            resume,
            split_size,
            split_duration,
            quiet,
            micro_policy,
            converged_within,
        } = self;
        let positive = |flag: &str, v: Option<f64>| match v {
            Some(x) if !(x.is_finite() && x > 0.0) => {
                anyhow::bail!("{flag} {x}: must be a number > 0")
            }
            _ => Ok(()),
        };
        positive("--split-size", split_size)?;
        positive("--split-duration", split_duration)?;
        let split = live::Split {
            max_bytes: split_size.map(|mb| (mb * 1e6) as u64),
            max_duration_ns: split_duration.map(schemas::sim_time_ns),
        };
        let scene = match &resume {
            Some(dir) => {
                let path = dir.join("scene.toml");
                if !path.is_file() {
                    anyhow::bail!(
                        "--resume {}: no scene.toml there; give the folder of a run that `coupler live` wrote",
                        dir.display()
                    );
                }
                SceneSource::load(Some(&path))?
            }
            None => SceneSource::load(scene.as_deref())?,
        };
        if attach && (micro_policy.is_some() || converged_within.is_some()) {
            anyhow::bail!(
                "--micro-policy and --converged-within cannot go with --attach: micro-dpm started by hand reads the policy from its scene file; write `micro_policy` and `converged_within` under [coupler] in the scene and start all three with it"
            );
        }
        let mut keys: Vec<(&str, toml_edit::Value)> = Vec::new();
        if let Some(p) = &micro_policy {
            if schemas::scene::MicroPolicy::from_name(p).is_none() {
                anyhow::bail!("--micro-policy {p}: say `full`, `until-converged` or `bursts`");
            }
            keys.push(("micro_policy", p.as_str().into()));
        }
        if let Some(w) = converged_within {
            keys.push(("converged_within", w.into()));
        }
        let scene = scene
            .with_coupler_keys(&keys)
            .context("setting the command line's [coupler] keys")?;
        let run_id = match run_id {
            Some(id) => id,
            None if attach => {
                anyhow::bail!("--attach needs --run-id (the one the other two were started with)")
            }
            None => format!(
                "run-{}-{}",
                std::process::id(),
                schemas::wall_clock_ns() % 1_000_000_000
            ),
        };
        Ok(live::LiveArgs {
            scene,
            resume,
            out_dir: out,
            force,
            run_id,
            attach,
            quiet,
            split,
        })
    }
}

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("coupler: {}", schemas::terminal::message(&format!("{e:#}")));
            ExitCode::from(2)
        }
    }
}

fn run() -> Result<ExitCode> {
    let cli = Cli::parse();
    if !matches!(cli.command, Command::Live(_) | Command::Play { .. }) {
        schemas::signals::quiet_on_broken_pipe();
    }
    match cli.command {
        Command::Live(options) => {
            let args = options.into_args()?;
            let stop = schemas::signals::stop_flag().context("installing the Ctrl-C handler")?;
            return live::live(args, stop);
        }
        Command::Play {
            recording,
            run_id,
            rate,
            start,
            end,
            expect_identical,
        } => {
            let stop = schemas::signals::stop_flag().context("installing the Ctrl-C handler")?;
            return schemas::signals::unless_interrupted(
                play::play(
                    play::PlayArgs {
                        recording,
                        run_id,
                        rate,
                        start_s: start,
                        end_s: end,
                        expect_identical,
                    },
                    stop.clone(),
                ),
                &stop,
            );
        }
        Command::Table {
            scenes,
            out,
            statistics_from,
            end,
            window,
            resume,
            jobs,
            emit_jobs,
            rows_only,
            merge,
        } => {
            let args = table::TableArgs {
                scenes,
                out,
                statistics_from_s: statistics_from,
                end_s: end,
                window_s: window,
                resume,
                jobs,
                rows_only,
                checkpoints: true,
            };
            match (merge, emit_jobs) {
                (Some(dir), _) => table::jobs::merge(&dir)?,
                (None, Some(kind)) => table::jobs::emit(&args, kind)?,
                (None, None) => table::table(args)?,
            }
        }
        Command::Accuracy {
            chart_from: Some(json),
            out,
            ..
        } => println!("{}", accuracy::redraw(&json, &out)?.display()),
        Command::Accuracy {
            scene,
            out,
            reference_end,
            end,
            statistics_from,
            window,
            variants,
            chart_from: None,
        } => accuracy::accuracy(accuracy::AccuracyArgs {
            // clap requires both without --chart-from
            scene: scene.context("a scene")?,
            out,
            statistics_from_s: statistics_from,
            window_s: window,
            reference_end_s: reference_end.context("--reference-end")?,
            end_s: end,
            variants,
        })?,
        Command::Policies {
            full,
            runs,
            at,
            out,
        } => policies::policies(&full, &runs, &at, &out)?,
        Command::Refeed {
            recording,
            feeds,
            seed_runs,
            at,
            out,
        } => refeed::refeed(&recording, &feeds, &seed_runs, at.as_deref(), &out)?,
        Command::BenchRecorder { messages, out } => bench::bench_recorder(messages, out)?,
        Command::BenchEstimators {
            repeats,
            json,
            classes,
        } => bench::bench_estimators(repeats, json, classes)?,
        Command::Report { recording, out, at } => {
            let out = out.unwrap_or_else(|| {
                if recording.is_dir() {
                    recording.join("report")
                } else {
                    recording
                        .parent()
                        .unwrap_or(std::path::Path::new("."))
                        .join("report")
                }
            });
            report::report(&recording, &out, &at)?;
            eprintln!(
                "coupler: report written to {}",
                out.join("index.html").display()
            );
        }
        Command::Compare { a, b, out } => report::compare(&a, &b, &out)?,
        Command::Info { recording } => info::info(&recording)?,
        Command::Recover { recording, out } if recording.is_dir() => {
            let out = out.unwrap_or_else(|| {
                let mut name = recording.as_os_str().to_owned();
                name.push("-recovered");
                PathBuf::from(name)
            });
            info::recover_folder(&recording, &out)?;
        }
        Command::Recover { recording, out } => {
            let out = out.unwrap_or_else(|| recording.with_extension("recovered.mcap"));
            info::recover(&recording, &out)?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

schemas::every_argument_has_help!(Cli);
