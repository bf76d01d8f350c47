//! The bed's own collision engine (`HardSpheres`: flow steps, Verlet lists,
//! the fast-particle search, walls) held against theory, without gas or
//! gravity [docs/model.md §2.3]:
//!
//! * collision for collision against the reference event-driven engine
//!   (`PeriodicBox`) where the two problems are the same: a cluster of
//!   spheres far from every wall and every periodic image, elastic and
//!   inelastic with friction;
//! * its collision rates per class pair in the bulk of a walled box
//!   against kinetic theory with Enskog's χ, elastic and cooling.

use micro_dpm::bed::hard_sphere_step::{Body, HardSpheres};
use micro_dpm::collision::{Contact, Vec3};
use micro_dpm::theory::event_driven::PeriodicBox;
use micro_dpm::theory::kinetic_theory::collision_rate;
use micro_dpm::theory::theory_checks::{
    D1_M, KINETIC_MODEL_TOLERANCE, PairCheck, gas_start, species,
};

/// Elastic, smooth spheres.
const ELASTIC: Contact = Contact {
    restitution: 1.0,
    friction: 0.0,
    tangential_restitution: 0.0,
};

fn bodies(spheres: &[(Vec3, Vec3, f64, f64, u32)], offset: f64) -> Vec<Body> {
    spheres
        .iter()
        .map(|&(x, v, radius, mass, class)| Body {
            x: x.add_scalar(offset),
            v,
            radius,
            mass,
            class,
        })
        .collect()
}

/// The cluster of a `side`³ lattice at `phi` (a cube of side L), put in
/// the middle of a box of side (1 + 2 `margin`) L: `HardSpheres` with
/// walls there, `PeriodicBox` with the same box, both run to `t_end_s`
/// (short enough that no sphere reaches a wall or the box's edge). The
/// collisions, their times and every final velocity must agree to
/// round-off.
fn same_as_periodic_box(
    phi: f64,
    side: usize,
    contact: Contact,
    margin: f64,
    t_end_s: f64,
    seed: u64,
) {
    let start = gas_start(phi, side, seed).unwrap();
    let l = start.box_m;
    let bodies = bodies(&start.spheres, margin * l);
    let n = bodies.len();
    let box_m = (1.0 + 2.0 * margin) * l;
    let size = Vec3::new(box_m, box_m, box_m);
    let mut bed = HardSpheres::new(size, contact, 0.0, 1000, &bodies);
    let dt = 1e-4;
    let steps = (t_end_s / dt).round() as usize;
    let mut bed_collisions: Vec<(f64, usize, usize)> = Vec::new();
    let mut log = Vec::new();
    for k in 0..steps {
        let mut pairs = Vec::new();
        bed.step(
            dt,
            |i, j| {
                pairs.push((i.min(j), i.max(j)));
                false
            },
            &mut log,
        )
        .unwrap();
        assert_eq!(pairs.len(), log.len());
        bed_collisions.extend(
            log.iter()
                .zip(&pairs)
                .map(|(c, &(i, j))| (k as f64 * dt + c.t_s, i, j)),
        );
        log.clear();
    }
    assert_eq!(
        bed.wall_collisions, 0,
        "a sphere reached a wall: not the same problem"
    );
    assert!(bed.builds > 1, "the Verlet lists were never rebuilt");

    let spheres: Vec<_> = bodies
        .iter()
        .map(|b| (b.x, b.v, b.radius, b.mass, b.class))
        .collect();
    let mut reference = PeriodicBox::new(box_m, contact, spheres);
    let mut ref_collisions = Vec::new();
    reference.run_until(steps as f64 * dt, |b, i, j| {
        ref_collisions.push((b.time_s(), i.min(j), i.max(j)))
    });

    let per_particle = 2.0 * ref_collisions.len() as f64 / n as f64;
    eprintln!(
        "φ = {phi}, e = {}: {} collisions ({per_particle:.1} per sphere), {} list builds, {} fast-particle searches",
        contact.restitution,
        ref_collisions.len(),
        bed.builds,
        bed.outrun_searches
    );
    assert!(
        per_particle > 2.0,
        "too few collisions to compare: {per_particle}"
    );
    assert_eq!(
        bed_collisions.len(),
        ref_collisions.len(),
        "collision counts"
    );
    // in time order; two independent collisions within round-off of each
    // other may come in either order, so pairs are compared as multisets
    // and times one by one
    for (k, (a, b)) in bed_collisions.iter().zip(&ref_collisions).enumerate() {
        assert!(
            (a.0 - b.0).abs() < 1e-9,
            "collision {k}: at {} s in the bed's engine, {} s in the reference",
            a.0,
            b.0
        );
    }
    let sorted = |v: &[(f64, usize, usize)]| {
        let mut p: Vec<(usize, usize)> = v.iter().map(|c| (c.1, c.2)).collect();
        p.sort_unstable();
        p
    };
    assert_eq!(
        sorted(&bed_collisions),
        sorted(&ref_collisions),
        "the pairs that collided"
    );
    // round-off (1e-16) grows with each collision (hard spheres are
    // chaotic: ~10^7 over a few collisions at φ = 0.1), while one missed,
    // extra or different collision would change a velocity by ~v itself
    let v_scale = bodies.iter().map(|b| b.v.norm()).fold(0.0, f64::max);
    for i in 0..n {
        let d = (bed.kin[i].v - reference.velocity(i)).norm();
        assert!(
            d < 1e-6 * v_scale,
            "sphere {i}: velocities differ by {d:e} m/s (speeds ~{v_scale:.3} m/s)"
        );
    }
}

#[test]
fn the_bed_engine_collides_as_the_event_driven_reference_elastic_dilute() {
    same_as_periodic_box(0.1, 7, ELASTIC, 3.0, 0.25, 1);
}

#[test]
fn the_bed_engine_collides_as_the_event_driven_reference_inelastic_dense() {
    // the bed's contact: e = 0.97, friction 0.3, β0 = 0.1 (spin changes too)
    same_as_periodic_box(0.3, 7, Contact::STUDY_TEXT, 1.0, 0.05, 2);
}

/// The walled box filled by the `side`³ lattice at `phi`, run by the
/// bed's engine, elastic for ~20 collisions per sphere (the lattice
/// melts), then with `contact` (walls specular) for `t_end_s`. Collisions are counted in the bulk (the
/// colliding sphere's centre at least 3 class-2 diameters from every
/// wall, where the density is the bulk's), each flow step's expectation
/// from that step's numbers and temperature of the bulk's spheres:
/// χ_ij π σ_ij² sqrt(8kT/(π m_ij)) n_i n_j V_bulk dt.
fn bulk_rates_against_kinetic_theory(
    phi: f64,
    side: usize,
    contact: Contact,
    dt: f64,
    t_end_s: f64,
    seed: u64,
) -> [(u64, f64); 3] {
    let start = gas_start(phi, side, seed).unwrap();
    let l = start.box_m;
    let bodies = bodies(&start.spheres, 0.0);
    let n = bodies.len();
    let mut bed = HardSpheres::new(Vec3::new(l, l, l), ELASTIC, 0.0, 1000, &bodies);
    bed.elastic_walls = true;
    let mut log = Vec::new();
    while bed.collisions < 20 * n as u64 {
        bed.step(dt, |_, _| false, &mut log).unwrap();
        log.clear();
    }
    bed.contact = contact;
    let margin = 3.0 * D1_M * 2f64.cbrt();
    let inside = |x: &Vec3| (0..3).all(|a| x[a] >= margin && x[a] <= l - margin);
    let bulk_volume = (l - 2.0 * margin).powi(3);
    let mut counted = [0u64; 3];
    let mut expected = [0.0f64; 3];
    let steps = (t_end_s / dt).round() as usize;
    let snapshot = |bed: &HardSpheres| {
        let (mut counts, mut kinetic) = ([0.0f64; 2], 0.0);
        for i in 0..n {
            if inside(&bed.kin[i].x) {
                counts[bed.class[i] as usize - 1] += 1.0;
                kinetic += 0.5 * bed.mass[i] * bed.kin[i].v.norm_squared();
            }
        }
        (counts, 2.0 * kinetic / (3.0 * (counts[0] + counts[1])))
    };
    let mut before = snapshot(&bed);
    for _ in 0..steps {
        let mut pairs = Vec::new();
        bed.step(
            dt,
            |i, j| {
                pairs.push((i, j));
                false
            },
            &mut log,
        )
        .unwrap();
        log.clear();
        // a sphere moves ~v dt ≪ d in a step: its place at the step's end
        // classifies the collision (the error is as often in as out)
        for &(i, j) in &pairs {
            if inside(&bed.kin[i].x) {
                counted[(bed.class[i] + bed.class[j] - 2) as usize] += 1;
            }
        }
        let after = snapshot(&bed);
        // the step's mean of the bulk's numbers and temperature
        let counts = [0, 1].map(|c| 0.5 * (before.0[c] + after.0[c]));
        let kt = 0.5 * (before.1 + after.1);
        let mix = species(counts, bulk_volume);
        let (n1, n2) = (counts[0], counts[1]);
        expected[0] += collision_rate(&mix, 0, 0, kt, n1 * n1 / 2.0, bulk_volume) * dt;
        expected[1] += collision_rate(&mix, 0, 1, kt, n1 * n2, bulk_volume) * dt;
        expected[2] += collision_rate(&mix, 1, 1, kt, n2 * n2 / 2.0, bulk_volume) * dt;
        before = after;
    }
    [0, 1, 2].map(|k| (counted[k], expected[k]))
}

fn assert_within(label: &str, checks: [(u64, f64); 3]) {
    // the tolerance `micro-dpm theory` holds kinetic theory to: ~1 % for
    // the BMCSL χ at φ ≤ 0.3 (the periodic box meets it so,
    // tests/kinetic.rs), plus three Poisson σ of the count
    for ((counted, expected), pair) in checks.iter().zip(["(1,1)", "(1,2)", "(2,2)"]) {
        let check = PairCheck {
            i: 0,
            j: 0,
            collisions: *counted,
            measured_per_s: *counted as f64,
            theory_per_s: *expected,
        };
        let (rel, tolerance) = (
            check.relative_error(),
            check.tolerance(KINETIC_MODEL_TOLERANCE),
        );
        eprintln!(
            "{label} {pair}: {counted} collisions in the bulk against {expected:.0} ({:+.2} %, tolerance {:.2} %)",
            100.0 * rel,
            100.0 * tolerance
        );
        assert!(
            *counted >= 5_000,
            "{label} {pair}: only {counted} collisions"
        );
        assert!(
            rel.abs() < tolerance,
            "{label} {pair}: {:+.2} % from kinetic theory",
            100.0 * rel
        );
    }
}

#[test]
#[ignore = "slow: ~13 s, a walled gas run to its statistics"]
fn the_bed_engine_meets_kinetic_theory_in_a_dilute_walled_gas() {
    let checks = bulk_rates_against_kinetic_theory(0.05, 14, ELASTIC, 1e-3, 8.0, 3);
    assert_within("φ = 0.05, elastic", checks);
}

#[test]
#[ignore = "slow: ~12 s, a walled gas run to its statistics"]
fn the_bed_engine_meets_kinetic_theory_in_a_dense_walled_gas() {
    let checks = bulk_rates_against_kinetic_theory(0.2, 14, ELASTIC, 2e-4, 2.0, 4);
    assert_within("φ = 0.2, elastic", checks);
}

#[test]
#[ignore = "slow: ~11 s, a cooling granular gas run down"]
fn the_bed_engine_meets_kinetic_theory_in_a_cooling_gas() {
    // e = 0.95, smooth: the gas cools (Haff's law), each step's
    // expectation follows its temperature; the cooling state's velocity
    // distribution (Sonine a2 ≈ −0.01 at this e, van Noije & Ernst) moves
    // the collision rate by 3 a2 / 16 ≈ −0.2 %, inside the tolerance
    let inelastic = Contact {
        restitution: 0.95,
        friction: 0.0,
        tangential_restitution: 0.0,
    };
    let checks = bulk_rates_against_kinetic_theory(0.2, 14, inelastic, 2e-4, 2.0, 5);
    assert_within("φ = 0.2, e = 0.95", checks);
}
