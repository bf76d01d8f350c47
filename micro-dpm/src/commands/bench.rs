//! `micro-dpm bench`: simulate a bed scene and print speed figures.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use micro_dpm::bed::{Bed, BedParams};
use schemas::scene::SceneSource;

/// Where the timed run ends.
#[derive(Debug, Clone, Copy)]
pub enum Until {
    /// At this simulated time, s.
    End(f64),
    /// After this many simulated seconds, s.
    For(f64),
    /// At the scene's end.
    SceneEnd,
}

/// The counters a bench reports as differences over the timed run (a bed
/// from a checkpoint carries its run's totals).
#[derive(Debug, Clone, Copy)]
struct Counts {
    collisions: u64,
    wall_collisions: u64,
    builds: u64,
    events: u64,
    iterations: u64,
}

impl Counts {
    fn of(bed: &Bed) -> Self {
        Counts {
            collisions: bed.spheres.collisions,
            wall_collisions: bed.spheres.wall_collisions,
            builds: bed.spheres.builds,
            events: bed.spheres.events,
            iterations: bed.gas.total_iterations,
        }
    }
}

pub fn bench(scene: &Path, from: Option<&Path>, until: Until, json: bool) -> Result<()> {
    let source = SceneSource::load(Some(scene))?;
    let Some(params) = BedParams::from_scene(&source.scene) else {
        bail!(
            "{}: `micro-dpm bench` needs a bed scene (scene.model = \"pseudo3d-bed\" or \"bed3d\")",
            source.display_name()
        );
    };
    let started = Instant::now();
    let mut bed = super::bed_start::start(&source, params, from)?;
    let t_start = bed.time_s();
    let end_s = match until {
        Until::End(t) => t,
        Until::For(d) => t_start + d,
        Until::SceneEnd => source.scene.time.end_s,
    };
    // to the ns: a checkpoint's time plus a duration is not exact in f64
    let sim_s = ((end_s - t_start) * 1e9).round() / 1e9;
    if !(sim_s > 0.0 && sim_s.is_finite()) {
        bail!(
            "nothing to time: the bed starts at t = {t_start} s and the run would end at {end_s} s; give `--for SECONDS`, or an `--end` after the start"
        );
    }
    let (bar, hook) = micro_dpm::bed::progress::bar(sim_s, json);
    bed.on_progress = Some(hook);
    let setup_s = started.elapsed().as_secs_f64();
    let particles = bed.particles();
    let counts0 = Counts::of(&bed);
    let t0 = Instant::now();
    let (mut dp_sum, mut dp_n, mut flux_sum) = (0.0, 0u64, 0.0);
    let steps = (sim_s / bed.params.dt_s).round() as u64;
    let mut wall0 = 0.0;
    let mut budget0 = [0.0; 3];
    for k in 0..steps {
        if k == steps / 2 {
            wall0 = bed.spheres.wall_impulse.iter().map(|j| j.z).sum::<f64>();
            budget0 = [
                bed.impulse_drag_z,
                bed.impulse_pressure_z,
                bed.impulse_gravity_z,
            ];
        }
        bed.flow_step(false)
            .with_context(|| format!("at t = {:.4} s", bed.time_s()))?;
        bed.snapshots.clear();
        if k >= steps / 2 {
            dp_sum += bed.gas.bottom_pressure();
            flux_sum += bed.gas.momentum_flux_pa();
            dp_n += 1;
        }
    }
    let wall_s = t0.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let (checkpoint_bytes, checkpoint_write_s) = checkpoint_cost(&bed)?;
    let checkpoint_share = checkpoint_write_s / (wall_s / sim_s) * 100.0;
    let phases = bed.phase_times();
    let other_s = (wall_s - phases.total_s()).max(0.0);
    let now = Counts::of(&bed);
    let collisions = now.collisions - counts0.collisions;
    let wall_collisions = now.wall_collisions - counts0.wall_collisions;
    let builds = now.builds - counts0.builds;
    let events = now.events - counts0.events;
    let iterations = now.iterations - counts0.iterations;
    let threads = rayon_threads();
    let particle_steps = particles as f64 * steps as f64;
    let dp = dp_sum / dp_n.max(1) as f64;
    let flux = flux_sum / dp_n.max(1) as f64;
    let weight = bed.weight_per_area_pa();
    let area = bed.params.size.x * bed.params.size.y;
    let wall_support = (bed.spheres.wall_impulse.iter().map(|j| j.z).sum::<f64>() - wall0)
        / (dp_n.max(1) as f64 * bed.params.dt_s * area);
    let per_pa = |now: f64, then: f64| (now - then) / (dp_n.max(1) as f64 * bed.params.dt_s * area);
    let budget = [
        per_pa(bed.impulse_drag_z, budget0[0]),
        per_pa(bed.impulse_pressure_z, budget0[1]),
        per_pa(bed.impulse_gravity_z, budget0[2]),
    ];
    // hard spheres: the events are processed one at a time, so their time
    // per simulated second is a floor no number of threads goes below
    let all_collisions = collisions + wall_collisions;
    let events_us_per_collision = if bed.soft.is_none() && all_collisions > 0 {
        1e6 * phases.events_s / all_collisions as f64
    } else {
        0.0
    };
    if json {
        println!(
            "{{\"particles\": {particles}, \"from_s\": {t_start}, \"sim_s\": {sim_s}, \"wall_s\": {wall_s:.3}, \"setup_s\": {setup_s:.3}, \"particle_steps_per_s\": {:.4e}, \"collisions_per_s\": {:.4e}, \"threads\": {threads}, \"collisions\": {collisions}, \"wall_collisions\": {}, \"list_builds\": {}, \"events_popped\": {}, \"neighbours_per_particle\": {:.2}, \"events_us_per_collision\": {events_us_per_collision:.4}, \"pressure_drop_pa\": {dp:.2}, \"checkpoint_bytes\": {checkpoint_bytes}, \"checkpoint_write_s\": {checkpoint_write_s:.4}, \"wall_support_pa\": {wall_support:.2}, \"weight_pa\": {weight:.2}, \"phases_s\": {{{}, \"other\": {other_s:.3}}}}}",
            particle_steps / wall_s,
            collisions as f64 / wall_s,
            wall_collisions,
            builds,
            events,
            bed.spheres.neighbours_per_particle(),
            phases
                .rows()
                .iter()
                .map(|(name, t)| format!("\"{name}\": {t:.3}"))
                .collect::<Vec<_>>()
                .join(", "),
        );
    } else {
        println!("particles            {particles}");
        if from.is_some() {
            println!("from                 t = {t_start} s (the checkpoint's bed)");
        }
        println!("sim_s                {sim_s}");
        println!("wall_s               {wall_s:.3}   (set-up {setup_s:.3} s)");
        println!("particle_steps_per_s {:.4e}", particle_steps / wall_s);
        println!(
            "collisions_per_s     {:.4e}   ({collisions} pair, {} wall collisions; {} list builds)",
            collisions as f64 / wall_s,
            wall_collisions,
            builds
        );
        println!("threads              {threads}");
        let share = |t: f64| 100.0 * t / wall_s.max(f64::MIN_POSITIVE);
        let split: Vec<String> = phases
            .rows()
            .iter()
            .chain(&[("other", other_s)])
            .map(|(name, t)| format!("{name} {t:.2} s ({:.0} %)", share(*t)))
            .collect();
        println!("wall time by phase   {}", split.join(", "));
        if events_us_per_collision > 0.0 {
            println!(
                "events               {:.2} popped per collision (stale ones included), {:.1} listed neighbours per particle at the end",
                events as f64 / all_collisions as f64,
                bed.spheres.neighbours_per_particle()
            );
            println!(
                "serial floor         events {events_us_per_collision:.2} µs per collision, one at a time: {:.1} s of wall per simulated s at any thread count",
                phases.events_s / sim_s
            );
        }
        println!(
            "checkpoint           {:.2} MB written in {:.1} ms: {checkpoint_share:.3} % of the wall time of a simulated second (time.checkpoint_every_s = 1)",
            checkpoint_bytes as f64 / 1e6,
            checkpoint_write_s * 1e3
        );
        println!(
            "pressure solve       {:.1} iterations per step",
            iterations as f64 / steps.max(1) as f64
        );
        if let Some(soft) = &bed.soft {
            println!(
                "soft spheres         {} substeps of {:.3e} s per flow step",
                soft.substeps_per(bed.params.dt_s),
                bed.params.dt_s / soft.substeps_per(bed.params.dt_s) as f64
            );
        }
        println!(
            "particle budget      drag {:.1} + pressure {:.1} + gravity {:.1} + walls {wall_support:.1} = {:.1} Pa (second half)",
            budget[0],
            budget[1],
            budget[2],
            budget.iter().sum::<f64>() + wall_support
        );
        println!(
            "pressure drop        {dp:.1} Pa over the second half, wall support {wall_support:.1} Pa, gas momentum flux {flux:.1} Pa, weight/area {weight:.1} Pa"
        );
    }
    Ok(())
}

/// The size of the bed's checkpoint and the time to write it (serialise,
/// write, sync, rename), the median of five writes into a scratch folder.
fn checkpoint_cost(bed: &Bed) -> Result<(u64, f64)> {
    let dir = std::env::temp_dir().join(format!("fbagg-bench-ckpt-{}", std::process::id()));
    let header = schemas::checkpoint::Header {
        format: schemas::checkpoint::FORMAT,
        process: "micro-dpm".into(),
        scene_hash: 0,
        windows_done: 1,
        t_s: bed.time_s(),
        published: Vec::new(),
    };
    let mut times = Vec::new();
    let mut bytes = 0;
    for _ in 0..5 {
        let t = Instant::now();
        let path = schemas::checkpoint::write(&dir, schemas::topics::Process::Micro, &header, bed)?;
        times.push(t.elapsed().as_secs_f64());
        bytes = std::fs::metadata(&path)?.len();
    }
    let _ = std::fs::remove_dir_all(&dir);
    times.sort_by(f64::total_cmp);
    Ok((bytes, times[2]))
}

fn rayon_threads() -> usize {
    rayon::current_num_threads()
}
