//! `micro-dpm bench`: simulate a bed scene and print speed figures.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use micro_dpm::bed::phase_times::PhaseTimes;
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
    work: micro_dpm::bed::hard_sphere_step::Work,
}

impl Counts {
    fn of(bed: &Bed) -> Self {
        Counts {
            collisions: bed.spheres.collisions,
            wall_collisions: bed.spheres.wall_collisions,
            builds: bed.spheres.builds,
            events: bed.spheres.events,
            iterations: bed.gas.total_iterations,
            work: bed.spheres.work,
        }
    }
}

/// What one bench measured: the timed run's speed, where its time went,
/// and the bed's force budget over its second half.
struct Measured {
    particles: usize,
    from_s: f64,
    sim_s: f64,
    steps: u64,
    wall_s: f64,
    setup_s: f64,
    threads: usize,
    /// Differences over the timed run.
    counts: Counts,
    phases: PhaseTimes,
    /// Wall time outside the phases, s.
    other_s: f64,
    neighbours_per_particle: f64,
    /// The events' serial floor, µs per pair or wall collision (hard spheres).
    events_us_per_collision: f64,
    checkpoint_bytes: u64,
    checkpoint_write_s: f64,
    /// CRC-32 of the bed's state at the end (as a checkpoint holds it,
    /// without the file's header): two binaries that ran the same bed bit
    /// for bit print the same digest, whatever their checkpoint format.
    state_crc32: u32,
    /// Soft spheres: substeps per flow step.
    substeps: Option<u64>,
    dt_s: f64,
    half: SecondHalf,
}

/// The bed's vertical momentum budget over the second half of the timed
/// run, Pa (per unit cross-section).
struct SecondHalf {
    pressure_drop_pa: f64,
    momentum_flux_pa: f64,
    weight_pa: f64,
    wall_support_pa: f64,
    /// Drag, pressure and gravity on the particles.
    budget_pa: [f64; 3],
}

impl Counts {
    /// The counts since `then`.
    fn since(self, then: Counts) -> Counts {
        Counts {
            collisions: self.collisions - then.collisions,
            wall_collisions: self.wall_collisions - then.wall_collisions,
            builds: self.builds - then.builds,
            events: self.events - then.events,
            iterations: self.iterations - then.iterations,
            work: micro_dpm::bed::hard_sphere_step::Work {
                predictions: self.work.predictions - then.work.predictions,
                partners: self.work.partners - then.work.partners,
                first_pass_tests: self.work.first_pass_tests - then.work.first_pass_tests,
            },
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
    let m = timed_run(&mut bed, sim_s, setup_s)?;
    bar.finish_and_clear();
    if json {
        print_json(&m);
    } else {
        print_text(&m, from.is_some());
    }
    Ok(())
}

/// Runs the bed for `sim_s` without aggregation and measures it.
fn timed_run(bed: &mut Bed, sim_s: f64, setup_s: f64) -> Result<Measured> {
    let from_s = bed.time_s();
    let counts0 = Counts::of(bed);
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
    let (checkpoint_bytes, checkpoint_write_s, state_crc32) = checkpoint_cost(bed)?;
    let phases = bed.phase_times();
    let counts = Counts::of(bed).since(counts0);
    let area = bed.params.size.x * bed.params.size.y;
    let per_pa = |now: f64, then: f64| (now - then) / (dp_n.max(1) as f64 * bed.params.dt_s * area);
    let half = SecondHalf {
        pressure_drop_pa: dp_sum / dp_n.max(1) as f64,
        momentum_flux_pa: flux_sum / dp_n.max(1) as f64,
        weight_pa: bed.weight_per_area_pa(),
        wall_support_pa: per_pa(
            bed.spheres.wall_impulse.iter().map(|j| j.z).sum::<f64>(),
            wall0,
        ),
        budget_pa: [
            per_pa(bed.impulse_drag_z, budget0[0]),
            per_pa(bed.impulse_pressure_z, budget0[1]),
            per_pa(bed.impulse_gravity_z, budget0[2]),
        ],
    };
    // hard spheres: the events are processed one at a time, so their time
    // per simulated second is a floor no number of threads goes below
    let all_collisions = counts.collisions + counts.wall_collisions;
    let events_us_per_collision = if bed.soft.is_none() && all_collisions > 0 {
        1e6 * phases.events_s / all_collisions as f64
    } else {
        0.0
    };
    Ok(Measured {
        particles: bed.particles(),
        from_s,
        sim_s,
        steps,
        wall_s,
        setup_s,
        threads: rayon::current_num_threads(),
        counts,
        phases,
        other_s: (wall_s - phases.total_s()).max(0.0),
        neighbours_per_particle: bed.spheres.neighbours_per_particle(),
        events_us_per_collision,
        checkpoint_bytes,
        checkpoint_write_s,
        state_crc32,
        substeps: bed.soft.as_ref().map(|s| s.substeps_per(bed.params.dt_s)),
        dt_s: bed.params.dt_s,
        half,
    })
}

/// One JSON object on stdout (the form `scripts/bench-scaling` reads).
fn print_json(m: &Measured) {
    let c = &m.counts;
    let particle_steps = m.particles as f64 * m.steps as f64;
    println!(
        "{{\"particles\": {}, \"from_s\": {}, \"sim_s\": {}, \"wall_s\": {:.3}, \"setup_s\": {:.3}, \"particle_steps_per_s\": {:.4e}, \"collisions_per_s\": {:.4e}, \"threads\": {}, \"collisions\": {}, \"wall_collisions\": {}, \"list_builds\": {}, \"events_popped\": {}, \"neighbours_per_particle\": {:.2}, \"predictions\": {}, \"partners_tested\": {}, \"first_pass_tests\": {}, \"events_us_per_collision\": {:.4}, \"pressure_drop_pa\": {:.2}, \"checkpoint_bytes\": {}, \"checkpoint_write_s\": {:.4}, \"state_crc32\": \"{:08x}\", \"wall_support_pa\": {:.2}, \"weight_pa\": {:.2}, \"phases_s\": {{{}, \"other\": {:.3}}}}}",
        m.particles,
        m.from_s,
        m.sim_s,
        m.wall_s,
        m.setup_s,
        particle_steps / m.wall_s,
        c.collisions as f64 / m.wall_s,
        m.threads,
        c.collisions,
        c.wall_collisions,
        c.builds,
        c.events,
        m.neighbours_per_particle,
        c.work.predictions,
        c.work.partners,
        c.work.first_pass_tests,
        m.events_us_per_collision,
        m.half.pressure_drop_pa,
        m.checkpoint_bytes,
        m.checkpoint_write_s,
        m.state_crc32,
        m.half.wall_support_pa,
        m.half.weight_pa,
        m.phases
            .rows()
            .iter()
            .map(|(name, t)| format!("\"{name}\": {t:.3}"))
            .collect::<Vec<_>>()
            .join(", "),
        m.other_s,
    );
}

/// The figures as lines for a reader.
fn print_text(m: &Measured, from_checkpoint: bool) {
    let c = &m.counts;
    let wall_s = m.wall_s;
    println!("particles            {}", m.particles);
    if from_checkpoint {
        println!(
            "from                 t = {} s (the checkpoint's bed)",
            m.from_s
        );
    }
    println!("sim_s                {}", m.sim_s);
    println!(
        "wall_s               {wall_s:.3}   (set-up {:.3} s)",
        m.setup_s
    );
    println!(
        "particle_steps_per_s {:.4e}",
        m.particles as f64 * m.steps as f64 / wall_s
    );
    println!(
        "collisions_per_s     {:.4e}   ({} pair, {} wall collisions; {} list builds)",
        c.collisions as f64 / wall_s,
        c.collisions,
        c.wall_collisions,
        c.builds
    );
    println!("threads              {}", m.threads);
    let share = |t: f64| 100.0 * t / wall_s.max(f64::MIN_POSITIVE);
    let split: Vec<String> = m
        .phases
        .rows()
        .iter()
        .chain(&[("other", m.other_s)])
        .map(|(name, t)| format!("{name} {t:.2} s ({:.0} %)", share(*t)))
        .collect();
    println!("wall time by phase   {}", split.join(", "));
    if m.events_us_per_collision > 0.0 {
        println!(
            "events               {:.2} popped per collision (stale ones included), {:.1} listed neighbours per particle at the end",
            c.events as f64 / (c.collisions + c.wall_collisions) as f64,
            m.neighbours_per_particle
        );
        let w = c.work;
        println!(
            "work                 {:.2} re-predictions per collision of {:.1} partners each; {:.3e} first-pass pair tests per flow step",
            w.predictions as f64 / (c.collisions + c.wall_collisions) as f64,
            w.partners as f64 / w.predictions.max(1) as f64,
            w.first_pass_tests as f64 / m.steps.max(1) as f64
        );
        println!(
            "serial floor         events {:.2} µs per collision, one at a time: {:.1} s of wall per simulated s at any thread count",
            m.events_us_per_collision,
            m.phases.events_s / m.sim_s
        );
    }
    println!(
        "checkpoint           {:.2} MB written in {:.1} ms: {:.3} % of the wall time of a simulated second (time.checkpoint_every_s = 1)",
        m.checkpoint_bytes as f64 / 1e6,
        m.checkpoint_write_s * 1e3,
        m.checkpoint_write_s / (wall_s / m.sim_s) * 100.0
    );
    println!(
        "state                {:08x} (CRC-32 of the bed's state at the end: equal for binaries that ran the same bed bit for bit)",
        m.state_crc32
    );
    println!(
        "pressure solve       {:.1} iterations per step",
        c.iterations as f64 / m.steps.max(1) as f64
    );
    if let Some(n) = m.substeps {
        println!(
            "soft spheres         {n} substeps of {:.3e} s per flow step",
            m.dt_s / n as f64
        );
    }
    let h = &m.half;
    println!(
        "particle budget      drag {:.1} + pressure {:.1} + gravity {:.1} + walls {:.1} = {:.1} Pa (second half)",
        h.budget_pa[0],
        h.budget_pa[1],
        h.budget_pa[2],
        h.wall_support_pa,
        h.budget_pa.iter().sum::<f64>() + h.wall_support_pa
    );
    println!(
        "pressure drop        {:.1} Pa over the second half, wall support {:.1} Pa, gas momentum flux {:.1} Pa, weight/area {:.1} Pa",
        h.pressure_drop_pa, h.wall_support_pa, h.momentum_flux_pa, h.weight_pa
    );
}

/// The size of the bed's checkpoint and the time to write it (serialise,
/// write, sync, rename), the median of five writes into a scratch folder,
/// and the CRC-32 of the bed's state as the file holds it (its postcard
/// bytes: positions, velocities, gas, counters and random generator),
/// without the file's header, so that it does not change with the
/// checkpoint format.
fn checkpoint_cost(bed: &Bed) -> Result<(u64, f64, u32)> {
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
    let crc = schemas::checkpoint::state_crc32(bed)?;
    let _ = std::fs::remove_dir_all(&dir);
    times.sort_by(f64::total_cmp);
    Ok((bytes, times[2], crc))
}
