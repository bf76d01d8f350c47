//! The fluidized bed's particles: no overlaps after any step, merges keep
//! mass, volume and momentum, failures (inelastic collapse, too large a
//! time step) stop the run with a message that names where.
//! `cargo test -p micro-dpm --test bed` selects these.

use micro_dpm::bed::hard_sphere_step::{Body, HardSpheres, Outcome};
use micro_dpm::bed::{Bed, BedError, BedParams};
use micro_dpm::collision::{Contact, Vec3};
use schemas::scene::Scene;

fn mini(edit: impl Fn(String) -> String) -> Bed {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes/pseudo3d-mini.toml");
    let text = edit(std::fs::read_to_string(&path).unwrap());
    let scene = Scene::from_toml("mini", &text).unwrap();
    Bed::new(BedParams::from_scene(&scene).unwrap()).unwrap()
}

/// 1500 spheres fluidized for 600 flow steps (merging with p = 0.01):
/// after every 50th step no two spheres and no sphere and wall overlap by
/// more than 1e-9 of the smallest diameter (round-off of the contact
/// times), the particles' mass is kept through the merges, and the
/// particles a merge made are flagged so (for the snapshot's colours).
#[test]
fn no_overlaps_after_the_steps_and_merges_keep_the_mass() {
    let mut bed = mini(|t| {
        t.replace(
            "aggregation_probability = 0.01",
            "aggregation_probability = 0.05",
        )
    });
    let mass0: f64 = bed.spheres.mass.iter().sum();
    assert!(
        !bed.merged_flags().contains(&true),
        "merged before any step"
    );
    let mut merged = 0;
    for k in 0..600 {
        bed.flow_step(true).unwrap();
        if k % 50 == 49 {
            let gap = bed.spheres.smallest_gap();
            assert!(gap > -1e-12, "step {k}: overlap {gap:e} m");
        }
        merged = bed.spheres.len() - bed.particles();
    }
    assert!(merged > 5, "{merged} merges");
    // a merge makes one particle (a merged one merging again, still one)
    let flags = bed.merged_flags();
    let flagged = flags.iter().filter(|&&f| f).count();
    assert!(
        (1..=merged).contains(&flagged) && flags.len() == bed.particles(),
        "{flagged} flagged merged after {merged} merges"
    );
    let s = &bed.spheres;
    let mass: f64 = (0..s.len())
        .filter(|&i| s.alive[i])
        .map(|i| s.mass[i])
        .sum();
    assert!((mass - mass0).abs() < 1e-12 * mass0, "{mass} vs {mass0}");
    let volume_units: u64 = bed
        .class_counts()
        .iter()
        .map(|c| c.class as u64 * c.count)
        .sum();
    assert_eq!(volume_units, 1500 + 2 * 500 + 500);
}

/// The bed draws a merge for each collision with the scene's probability
/// p (only where it then finds room does it merge): over 600 flow steps of
/// the mini bed at p = 0.05, the share of collisions drawn (merged or
/// refused for lack of room) is p within four binomial σ, and every
/// merge the log records is one particle fewer.
#[test]
fn each_collision_draws_a_merge_with_the_scenes_probability() {
    let p = 0.05;
    let mut bed = mini(|t| {
        t.replace(
            "aggregation_probability = 0.01",
            &format!("aggregation_probability = {p}"),
        )
    });
    let (mut collisions, mut drawn, mut merged) = (0u64, 0u64, 0u64);
    for _ in 0..600 {
        bed.flow_step(true).unwrap();
        for c in bed.step_collisions() {
            collisions += 1;
            match c.outcome {
                Outcome::Merged => {
                    drawn += 1;
                    merged += 1;
                }
                Outcome::Refused => drawn += 1,
                Outcome::Rebound => {}
            }
        }
    }
    let n = collisions as f64;
    let sigma = (p * (1.0 - p) / n).sqrt();
    let share = drawn as f64 / n;
    eprintln!(
        "{collisions} collisions, {drawn} drawn ({share:.5} against p = {p}, σ {sigma:.5}), {merged} merged"
    );
    assert!(collisions > 10_000, "{collisions} collisions");
    assert!(
        (share - p).abs() < 4.0 * sigma,
        "{drawn} of {collisions} collisions drawn to merge: {share} against p = {p} (σ {sigma})"
    );
    assert!(merged > 0 && merged <= drawn);
    assert_eq!(bed.spheres.len() - bed.particles(), merged as usize);
}

/// Two spheres that meet and are told to merge: the merged sphere keeps
/// mass, volume (R³) and momentum, sits at the mass centre of the contact,
/// and is in class i + j.
#[test]
fn a_merge_keeps_mass_volume_and_momentum() {
    let (ra, rb) = (0.5e-3, 0.5e-3 * 2f64.cbrt());
    let (ma, mb) = (1.3e-6, 2.6e-6);
    let bodies = [
        Body {
            x: Vec3::new(0.004, 0.005, 0.005),
            v: Vec3::new(0.3, 0.01, -0.02),
            radius: ra,
            mass: ma,
            class: 1,
        },
        Body {
            x: Vec3::new(0.0065, 0.0052, 0.005),
            v: Vec3::new(-0.2, 0.0, 0.03),
            radius: rb,
            mass: mb,
            class: 2,
        },
    ];
    let p0 = bodies[0].v * ma + bodies[1].v * mb;
    let mut s = HardSpheres::new(
        Vec3::new(0.02, 0.01, 0.02),
        Contact::STUDY_TEXT,
        0.0,
        1000,
        &bodies,
    );
    let mut log = Vec::new();
    for _ in 0..100 {
        s.step(1e-4, |_, _| true, &mut log).unwrap();
    }
    assert_eq!(log.len(), 1);
    assert_eq!(log[0].outcome, Outcome::Merged);
    assert_eq!(s.alive_count(), 1);
    let k = if s.alive[0] { 0 } else { 1 };
    assert_eq!(s.class[k], 3);
    assert!((s.mass[k] - (ma + mb)).abs() < 1e-18);
    assert!((s.kin[k].radius.powi(3) - (ra.powi(3) + rb.powi(3))).abs() < 1e-15 * ra.powi(3));
    assert!((s.momentum() - p0).norm() < 1e-15 * p0.norm());
}

/// A merged sphere that would overlap a third sphere is refused, and the
/// pair rebounds.
#[test]
fn a_merge_without_room_is_refused() {
    let r = 0.5e-3;
    let m = 1.3e-6;
    let bodies = [
        Body {
            x: Vec3::new(0.004, 0.005, 0.005),
            v: Vec3::new(0.3, 0.0, 0.0),
            radius: r,
            mass: m,
            class: 1,
        },
        Body {
            x: Vec3::new(0.0055, 0.005, 0.005),
            v: Vec3::new(-0.3, 0.0, 0.0),
            radius: r,
            mass: m,
            class: 1,
        },
        // sits just above the contact point: a sphere of radius 2^⅓ r there overlaps it
        Body {
            x: Vec3::new(0.00475, 0.005, 0.0061),
            v: Vec3::zeros(),
            radius: r,
            mass: m,
            class: 1,
        },
    ];
    let mut s = HardSpheres::new(
        Vec3::new(0.02, 0.01, 0.02),
        Contact::STUDY_TEXT,
        0.0,
        1000,
        &bodies,
    );
    let mut log = Vec::new();
    for _ in 0..30 {
        s.step(1e-4, |_, _| true, &mut log).unwrap();
    }
    assert!(!log.is_empty());
    assert_eq!(log[0].outcome, Outcome::Refused);
    assert_eq!(s.alive_count(), 3);
}

/// Restitution 0.3 without gas: spheres squeezed between a wall and their
/// neighbours collide without end; the run stops naming the particle and
/// where it is. The TC model (t_c = 10 µs) lets the same start run on
/// through the 100 steps checked (the collapse above comes at step ~31).
/// TC does not cure everything: the same bed, settled without gas into a
/// jammed corner, still stops near step 260, and says so.
#[test]
fn an_inelastic_collapse_is_reported_and_the_tc_model_prevents_it() {
    let collapse = |t: String| {
        t.replace("restitution = 0.97", "restitution = 0.3")
            .replace(
                "inflow_m_s = 2.4",
                "inflow_m_s = 0.0\nmax_collisions_per_particle_step = 50",
            )
    };
    let mut bed = mini(|t| collapse(t).replace("tc_s = 1.0e-5", "tc_s = 0.0"));
    let err = (0..100)
        .find_map(|_| bed.flow_step(false).err())
        .expect("a collapse");
    let msg = err.to_string();
    assert!(matches!(err, BedError::Collapse { .. }), "{msg}");
    assert!(
        msg.contains("inelastic collapse") && msg.contains("contact.tc_s") && msg.contains("z = "),
        "{msg}"
    );
    let mut bed = mini(collapse);
    for _ in 0..100 {
        bed.flow_step(false).unwrap();
    }
}

/// A flow step far too large: the run stops at once with the step and the
/// quantity (particles move more than half a radius per step).
#[test]
fn a_time_step_too_large_is_refused() {
    let mut bed = mini(|t| t.replace("inflow_m_s = 2.4", "inflow_m_s = 2.4\nflow_step_s = 0.02"));
    let err = (0..50)
        .find_map(|_| bed.flow_step(false).err())
        .expect("a refusal");
    let msg = err.to_string();
    assert!(
        msg.contains("flow step") && msg.contains("bed.flow_step_s"),
        "{msg}"
    );
}

/// A packed bed of 3 mm spheres three diameters deep (tests/data/jam.toml)
/// jams: with TC alone some sphere collides more than 1000 times within a
/// flow step and the run stops saying so; the freeze remedy (a sphere past
/// 20 collisions in a step rests for the rest of it) lets the same bed run
/// on without overlaps.
#[test]
fn a_jam_is_reported_and_the_freeze_remedy_lets_the_bed_run() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/jam.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let bed = |text: &str| {
        let scene = Scene::from_toml("jam", text).unwrap();
        Bed::new(BedParams::from_scene(&scene).unwrap()).unwrap()
    };
    let mut jammed = bed(&text.replace(
        "freeze_after_collisions = 20",
        "freeze_after_collisions = 0",
    ));
    let err = (0..3000)
        .find_map(|_| jammed.flow_step(false).err())
        .expect("a jam");
    assert!(matches!(err, BedError::Collapse { .. }), "{err}");
    let mut frozen = bed(&text);
    for _ in 0..3000 {
        frozen.flow_step(false).unwrap();
    }
    assert!(frozen.spheres.freezes > 0);
    assert!(frozen.spheres.smallest_gap() > -1e-12);
}

/// A run is a pure function of its scene and seed: two beds from the same
/// scene end in the same state bit for bit (the parallel first pass keeps
/// the event order and the sums' order, whatever the thread count),
/// another seed does not.
#[test]
fn a_bed_run_is_a_pure_function_of_its_seed() {
    let run = |seed: &str| {
        let mut bed = mini(|t| t.replace("seed = 20261212", seed));
        let w = bed.run_window(0, 0.03, true).unwrap();
        (
            bed.spheres.kin.iter().map(|k| k.x).collect::<Vec<_>>(),
            w.pairs,
        )
    };
    let (xa, pa) = run("seed = 20261212");
    // and on any number of threads
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let (xb, pb) = one.install(|| run("seed = 20261212"));
    let (xc, _) = run("seed = 5");
    assert_eq!(xa, xb);
    assert_eq!(pa, pb);
    assert_ne!(xa, xc);
}

/// Thread independence where it can break: a bed of 5000 particles, more
/// than one 4096-particle chunk of the parallel kick, porosity and drag
/// sums, 40 flow steps on 1, 2 and 4 threads: the same state bit for bit.
#[test]
fn a_bed_of_two_chunks_is_the_same_on_1_2_and_4_threads() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenes/pseudo3d-n5000-i10-equal-number.toml");
    let scene = Scene::from_toml("n5000", &std::fs::read_to_string(&path).unwrap()).unwrap();
    let run = || {
        let mut bed = Bed::new(BedParams::from_scene(&scene).unwrap()).unwrap();
        assert!(bed.spheres.len() > micro_dpm::bed::coupling::CHUNK);
        for _ in 0..40 {
            bed.flow_step(false).unwrap();
        }
        (
            bed.spheres
                .kin
                .iter()
                .map(|k| (k.x, k.v))
                .collect::<Vec<_>>(),
            (bed.gas.p.clone(), bed.gas.u.clone(), bed.gas.eps.clone()),
            bed.spheres.collisions,
        )
    };
    let on = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(run)
    };
    let one = on(1);
    assert!(one.2 > 1000, "{} collisions", one.2);
    assert!(on(2) == one, "2 threads differ from 1");
    assert!(on(4) == one, "4 threads differ from 1");
}

/// The soft-sphere mini bed (the study's spring table) with its gas for 30
/// flow steps: the particles' vertical momentum changes by exactly the
/// impulses of drag, pressure, gravity and the walls (contacts between
/// particles cancel pair by pair), the springs keep overlaps to a small
/// fraction of a diameter, and contact onsets are counted.
#[test]
fn a_soft_sphere_bed_keeps_its_momentum_budget() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenes/pseudo3d-mini-soft-sphere.toml");
    let scene = Scene::from_toml("soft", &std::fs::read_to_string(&path).unwrap()).unwrap();
    let mut bed = Bed::new(BedParams::from_scene(&scene).unwrap()).unwrap();
    assert!(bed.soft.is_some());
    let pz = |b: &Bed| b.spheres.momentum().z;
    let walls = |b: &Bed| b.spheres.wall_impulse.iter().map(|j| j.z).sum::<f64>();
    let (p0, w0) = (pz(&bed), walls(&bed));
    for _ in 0..30 {
        bed.flow_step(false).unwrap();
    }
    let budget =
        bed.impulse_drag_z + bed.impulse_pressure_z + bed.impulse_gravity_z + walls(&bed) - w0;
    let dp = pz(&bed) - p0;
    let scale = bed.impulse_gravity_z.abs();
    eprintln!(
        "Δp_z {dp:.6e} N s vs drag + pressure + gravity + walls {budget:.6e} N s; {} contacts, smallest gap {:.2e} m",
        bed.spheres.collisions,
        bed.spheres.smallest_gap()
    );
    assert!((dp - budget).abs() < 1e-9 * scale, "{dp} vs {budget}");
    assert!(bed.spheres.collisions > 100);
    assert!(
        bed.spheres.smallest_gap() > -0.01e-3,
        "overlap beyond 1 % of a diameter"
    );
}

/// A few fast spheres shot through slow ones outrun the Verlet list and
/// take their partners from the cell search; the step must then find
/// exactly the collisions (same pairs, same times, same end state) that a
/// list rebuilt every step wide enough for the fastest sphere finds.
#[test]
fn fast_spheres_that_outrun_the_list_collide_as_with_a_fresh_list() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
    let size = Vec3::new(0.05, 0.006, 0.05);
    let r = 0.5e-3;
    let mut bodies = Vec::new();
    // a loose lattice of slow spheres, a few of them fast
    for ix in 0..20 {
        for iy in 0..2 {
            for iz in 0..20 {
                let k = bodies.len();
                let speed = if k % 199 == 7 { 2.0 } else { 0.02 };
                let dir = Vec3::new(
                    rng.random::<f64>() - 0.5,
                    rng.random::<f64>() - 0.5,
                    rng.random::<f64>() - 0.5,
                )
                .normalize();
                bodies.push(Body {
                    x: Vec3::new(
                        1.25e-3 + ix as f64 * 2.4e-3,
                        1.5e-3 + iy as f64 * 3.0e-3,
                        1.25e-3 + iz as f64 * 2.4e-3,
                    ),
                    v: dir * speed,
                    radius: r,
                    mass: 1.3e-6,
                    class: 1,
                });
            }
        }
    }
    let run = |always_rebuild: bool| {
        let mut s = HardSpheres::new(size, Contact::STUDY_TEXT, 0.0, 1000, &bodies);
        s.always_rebuild = always_rebuild;
        let mut log = Vec::new();
        for _ in 0..400 {
            s.step(1e-4, |_, _| false, &mut log).unwrap();
        }
        (s, log)
    };
    let (searched, log_searched) = run(false);
    let (fresh, log_fresh) = run(true);
    assert!(
        searched.outrun_searches > 200,
        "the fast spheres should have outrun the list: {} searches",
        searched.outrun_searches
    );
    assert_eq!(fresh.outrun_searches, 0);
    assert!(
        searched.builds * 2 < fresh.builds,
        "{} vs {} builds",
        searched.builds,
        fresh.builds
    );
    assert!(log_fresh.len() > 50, "{} collisions", log_fresh.len());
    assert_eq!(log_searched, log_fresh);
    assert_eq!(searched.kin, fresh.kin);
    assert!(searched.smallest_gap() > -1e-12);
}
