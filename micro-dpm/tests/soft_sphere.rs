//! Soft spheres (linear spring–dashpot) against their exact binary
//! contact, conservation laws, and hard spheres on the same granular gas;
//! and where each fails: soft spheres at a substep too long for the
//! contact, hard spheres in a dense settled packing.
//! `cargo test -p micro-dpm soft` selects these.

use micro_dpm::bed::hard_sphere_step::{Body, HardSpheres};
use micro_dpm::bed::soft_sphere_step::{SoftContact, SoftSpheres};
use micro_dpm::collision::{Contact, Vec3};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use schemas::bed_spec::{contact_time_s, damping_ratio};

const D: f64 = 1e-3;
const RHO: f64 = 2500.0;
const K: f64 = 5e5; // the study's parameter table

fn mass(d: f64) -> f64 {
    RHO * std::f64::consts::PI / 6.0 * d.powi(3)
}

fn body(x: Vec3, v: Vec3, d: f64) -> Body {
    Body {
        x,
        v,
        radius: d / 2.0,
        mass: mass(d),
        class: 1,
    }
}

fn soft(restitution: f64, friction: f64) -> SoftContact {
    SoftContact {
        spring_n_per_m: K,
        damping_ratio: damping_ratio(restitution),
        friction,
    }
}

fn boxed(bodies: &[Body], size: Vec3) -> HardSpheres {
    HardSpheres::new(size, Contact::STUDY_TEXT, 0.0, 1000, bodies)
}

fn total_angular_momentum(s: &HardSpheres) -> Vec3 {
    (0..s.len())
        .filter(|&i| s.alive[i])
        .map(|i| {
            s.kin[i].x.cross(&(s.kin[i].v * s.mass[i]))
                + s.omega[i] * (0.4 * s.mass[i] * s.kin[i].radius * s.kin[i].radius)
        })
        .sum()
}

/// Two equal spheres 0.2 D apart in a 2 cm box, closing head on at ±u.
fn two_closing(u: f64) -> HardSpheres {
    boxed(
        &[
            body(
                Vec3::new(0.01 - 0.6 * D, 0.01, 0.01),
                Vec3::new(u, 0.0, 0.0),
                D,
            ),
            body(
                Vec3::new(0.01 + 0.6 * D, 0.01, 0.01),
                Vec3::new(-u, 0.0, 0.0),
                D,
            ),
        ],
        Vec3::new(0.02, 0.02, 0.02),
    )
}

/// Two equal spheres meet head on at ±u; returns (restitution measured,
/// relative momentum change, onsets).
fn head_on(e: f64, substep_s: f64) -> (f64, f64, u64) {
    let u = 0.5;
    let mut s = two_closing(u);
    let p0 = s.momentum();
    let mut k = SoftSpheres::new(soft(e, 0.0), substep_s, &s);
    let mut log = Vec::new();
    for _ in 0..20 {
        k.step(&mut s, 1e-4, &[Vec3::zeros(); 2], |_, _| false, &mut log)
            .unwrap();
    }
    let e_measured = (s.kin[1].v.x - s.kin[0].v.x) / (2.0 * u);
    (
        (e_measured),
        (s.momentum() - p0).norm() / (mass(D) * u),
        s.collisions,
    )
}

#[test]
fn soft_head_on_contact_returns_the_restitution_and_keeps_momentum() {
    let tc = contact_time_s(K, mass(D) / 2.0);
    for e in [0.98, 0.9, 0.7, 1.0] {
        let (measured, dp, onsets) = head_on(e, tc / 25.0);
        eprintln!("e = {e}: measured {measured:.5}, |Δp|/(m u) = {dp:.1e}");
        // symplectic Euler at h = t_c/25: the rebound speed is off by O(h/t_c)²
        assert!((measured - e).abs() < 0.005, "e = {e}: measured {measured}");
        assert!(dp < 1e-12, "momentum changed by {dp}");
        assert_eq!(onsets, 1, "one contact, one collision");
    }
}

#[test]
fn soft_head_on_contact_lasts_the_damped_half_period() {
    // the overlap of a linear spring–dashpot is δ(t) = (u/ω_d) e^(−ζω0 t)
    // sin(ω_d t), so the contact lasts π/ω_d = t_c / sqrt(1 − ζ²), t_c =
    // π sqrt(m_ab/k). Sampled every h = t_c/200 and the two crossings of
    // δ = 0 placed by linear interpolation (error ~ (h/t_c)² ≈ 3e-5);
    // symplectic Euler's phase error is ~ (ω0 h)²/24 ≈ 1e-5 for the spring,
    // but first order, ~ ζ ω0 h, for the dashpot it takes explicitly.
    let tc = contact_time_s(K, mass(D) / 2.0);
    for e in [1.0, 0.9, 0.7] {
        let u = 0.5;
        let mut s = two_closing(u);
        let h = tc / 200.0;
        let mut k = SoftSpheres::new(soft(e, 0.0), h, &s);
        let overlap = |s: &HardSpheres| D - (s.kin[1].x - s.kin[0].x).norm();
        let mut log = Vec::new();
        let (mut t, mut before) = (0.0, overlap(&s));
        let mut crossings = Vec::new();
        // 0.1 D apart at 2u: contact after 1e-4 s; run to twice that
        while t < 2.5e-4 {
            k.step(&mut s, h, &[Vec3::zeros(); 2], |_, _| false, &mut log)
                .unwrap();
            t += h;
            let now = overlap(&s);
            if (before <= 0.0) != (now <= 0.0) {
                crossings.push(t - h + h * before / (before - now));
            }
            before = now;
        }
        assert_eq!(crossings.len(), 2, "e = {e}: one contact: {crossings:?}");
        let zeta = damping_ratio(e);
        let expected = tc / (1.0 - zeta * zeta).sqrt();
        let measured = crossings[1] - crossings[0];
        eprintln!("e = {e}: contact {measured:.5e} s against t_c/sqrt(1 − ζ²) = {expected:.5e} s");
        let tolerance = 1e-4 + zeta * std::f64::consts::PI / 200.0;
        assert!(
            (measured / expected - 1.0).abs() < tolerance,
            "e = {e}: contact lasted {measured:e} s, theory {expected:e} s"
        );
        // and it ends with the restitution
        let e_measured = (s.kin[1].v.x - s.kin[0].v.x) / (2.0 * u);
        assert!((e_measured - e).abs() < 1e-3, "e = {e}: {e_measured}");
    }
}

#[test]
fn soft_spheres_fail_when_the_substep_does_not_resolve_the_contact() {
    // the scene refuses a substep above t_c/20; below it the contact is
    // resolved, far above it the restitution comes out wrong
    let tc = contact_time_s(K, mass(D) / 2.0);
    let (good, _, _) = head_on(0.98, tc / 20.0);
    let (bad, _, _) = head_on(0.98, tc / 1.5);
    eprintln!("e = 0.98: measured {good:.4} at t_c/20, {bad:.4} at t_c/1.5");
    assert!((good - 0.98).abs() < 0.01);
    assert!(
        (bad - 0.98).abs() > 0.05,
        "a step of 2/3 t_c should not give e"
    );
}

/// The oblique hit of [`soft_oblique_contacts_keep_angular_momentum_and_lose_energy`]
/// with friction coefficient `friction`: the spheres before and after.
fn oblique_hit(friction: f64) -> (HardSpheres, HardSpheres) {
    let size = Vec3::new(0.02, 0.02, 0.02);
    let bodies = [
        body(
            Vec3::new(0.01 - 0.7 * D, 0.01, 0.01 + 0.4 * D),
            Vec3::new(0.6, 0.1, 0.0),
            D,
        ),
        body(
            Vec3::new(0.01 + 0.7 * D, 0.01, 0.01),
            Vec3::new(-0.4, 0.0, 0.05),
            D * 2f64.cbrt(),
        ),
    ];
    let (s0, mut s) = (boxed(&bodies, size), boxed(&bodies, size));
    let tc = contact_time_s(K, mass(D) / 2.0);
    let mut k = SoftSpheres::new(soft(0.9, friction), tc / 25.0, &s);
    let mut log = Vec::new();
    for _ in 0..20 {
        k.step(&mut s, 1e-4, &[Vec3::zeros(); 2], |_, _| false, &mut log)
            .unwrap();
    }
    (s0, s)
}

fn kinetic_energy(s: &HardSpheres) -> f64 {
    (0..2)
        .map(|i| {
            0.5 * s.mass[i] * s.kin[i].v.norm_squared()
                + 0.2 * s.mass[i] * s.kin[i].radius.powi(2) * s.omega[i].norm_squared()
        })
        .sum()
}

#[test]
fn soft_oblique_contacts_keep_angular_momentum_and_lose_energy() {
    // an off-centre hit with friction spins both spheres; the contact
    // forces are internal, so Σ (x × m v + I ω) is kept
    let (before, s) = oblique_hit(0.3);
    let (l0, p0, e0) = (
        total_angular_momentum(&before),
        before.momentum(),
        kinetic_energy(&before),
    );
    let (l1, p1, e1) = (total_angular_momentum(&s), s.momentum(), kinetic_energy(&s));
    let scale = mass(D) * 0.5 * D;
    eprintln!(
        "ΔL/(m u d) = {:.1e}, Δp/(m u) = {:.1e}, energy {e0:.4e} → {e1:.4e} J, spins {:.1} {:.1} rad/s",
        (l1 - l0).norm() / scale,
        (p1 - p0).norm() / (mass(D) * 0.5),
        s.omega[0].norm(),
        s.omega[1].norm()
    );
    assert_eq!(s.collisions, 1);
    assert!(s.omega[0].norm() > 1.0, "friction must spin the spheres");
    assert!((l1 - l0).norm() < 1e-10 * scale);
    assert!((p1 - p0).norm() < 1e-12 * mass(D));

    // the energy: the impact's relative velocity (no forces before the
    // touch) split along the line of centres at the touch, reduced mass
    let (m1, m2) = (before.mass[0], before.mass[1]);
    let m_red = m1 * m2 / (m1 + m2);
    let (r, vr) = (
        before.kin[1].x - before.kin[0].x,
        before.kin[1].v - before.kin[0].v,
    );
    let reach = before.kin[0].radius + before.kin[1].radius;
    // |r + vr t| = reach, the earlier root
    let (a, b, c) = (
        vr.norm_squared(),
        r.dot(&vr),
        r.norm_squared() - reach * reach,
    );
    let t_hit = (-b - (b * b - a * c).sqrt()) / a;
    let normal = (r + vr * t_hit) / reach;
    let vn = vr.dot(&normal);
    let vt = (vr - normal * vn).norm();
    assert!(
        vt > 0.3 * vn.abs(),
        "the hit must be oblique: v_n {vn}, v_t {vt}"
    );
    // without friction only the normal motion loses energy: (1 − e²) of
    // its ½ m v_n², to the integrator's restitution. The explicit dashpot
    // raises e by up to ~2 ζ ω0 h (the head-on test above: +0.0021 at
    // e = 0.98 and t_c/20): here ζ = 0.034 and ω0 h = 0.11 (this pair's
    // t_c over the lightest pair's t_c/25), so e may be up to 0.007 high,
    // and 1 − e² up to 7 % low, never high
    let (_, smooth) = oblique_hit(0.0);
    let lost_smooth = e0 - kinetic_energy(&smooth);
    let loss_n = (1.0 - 0.9f64 * 0.9) * 0.5 * m_red * vn * vn;
    assert!(
        (0.92..=1.0).contains(&(lost_smooth / loss_n)),
        "frictionless: lost {lost_smooth:e} J against the normal {loss_n:e} J"
    );
    assert!(
        smooth.omega.iter().all(|w| w.norm() < 1e-9),
        "no friction, no spin"
    );
    // friction takes more, but at most what the tangential motion holds at
    // the contact point (sticking: ½ (2/7) m v_t² for solid spheres, no
    // spin before the hit)
    let by_friction = (e0 - e1) - lost_smooth;
    let loss_t_max = 0.5 * (2.0 / 7.0) * m_red * vt * vt;
    eprintln!(
        "frictionless loss / (1 − e²) ½ m v_n² = {:.4}; friction's share of ½ (2/7) m v_t² = {:.3}",
        lost_smooth / loss_n,
        by_friction / loss_t_max
    );
    assert!(
        by_friction > 0.01 * loss_t_max && by_friction <= loss_t_max,
        "friction took {by_friction:e} J; the tangential motion held {loss_t_max:e} J"
    );
}

#[test]
fn soft_wall_bounce_returns_the_restitution() {
    let size = Vec3::new(0.01, 0.01, 0.01);
    let mut s = boxed(
        &[body(
            Vec3::new(0.005, 0.005, 0.6 * D),
            Vec3::new(0.0, 0.0, -0.3),
            D,
        )],
        size,
    );
    let tc = contact_time_s(K, mass(D));
    let mut k = SoftSpheres::new(soft(0.9, 0.3), tc / 25.0, &s);
    let mut log = Vec::new();
    for _ in 0..10 {
        k.step(&mut s, 1e-4, &[Vec3::zeros(); 2], |_, _| false, &mut log)
            .unwrap();
    }
    let e = s.kin[0].v.z / 0.3;
    assert!((e - 0.9).abs() < 0.005, "wall restitution {e}");
    assert_eq!(s.wall_collisions, 1);
    // the wall took the whole momentum change
    let j = s.wall_impulse[4].z;
    assert!(
        (j - mass(D) * 0.3 * 1.9).abs() < 1e-3 * mass(D) * 0.3 * 1.9,
        "wall impulse {j}"
    );
}

/// Elastic smooth spheres at random in a walled box with speeds ~u.
fn granular_gas(n: usize, side: f64, seed: u64) -> Vec<Body> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let a = side / (n as f64).cbrt().ceil();
    let per = (side / a).round() as usize;
    (0..n)
        .map(|k| {
            let (ix, iy, iz) = (k / (per * per), (k / per) % per, k % per);
            let x = Vec3::new(ix as f64 + 0.5, iy as f64 + 0.5, iz as f64 + 0.5) * a;
            let v = Vec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            body(x, v, D)
        })
        .collect()
}

#[test]
#[ignore = "slow: ~17 s, a dilute gas with both contact models"]
fn soft_and_hard_spheres_count_the_same_collision_rate_in_a_dilute_gas() {
    // 512 elastic spheres at solids fraction 0.1: collisions are short
    // (t_c ≈ 3.6 µs against ~1 ms between them), so contact onsets and
    // hard-sphere collisions are the same events. Two runs of ~1.2e4
    // collisions each: their ratio scatters by ~1.3 %.
    let n = 512;
    let side = (n as f64 * std::f64::consts::PI / 6.0 * D.powi(3) / 0.1).cbrt();
    let size = Vec3::new(side, side, side);
    let bodies = granular_gas(n, side, 11);
    let elastic = Contact {
        restitution: 1.0,
        friction: 0.0,
        tangential_restitution: -1.0,
    };
    let (dt, steps) = (1e-4, 400);
    let mut hard = HardSpheres::new(size, elastic, 0.0, 1000, &bodies);
    let mut log = Vec::new();
    // both start from the lattice; skip the first 10 ms of mixing
    for k in 0..steps {
        if k == 100 {
            hard.collisions = 0;
        }
        hard.step(dt, |_, _| false, &mut log).unwrap();
        log.clear();
    }
    let mut s = boxed(&bodies, size);
    let tc = contact_time_s(K, mass(D) / 2.0);
    let mut k = SoftSpheres::new(soft(1.0, 0.0), tc / 25.0, &s);
    let ke0: f64 = (0..n)
        .map(|i| 0.5 * s.mass[i] * s.kin[i].v.norm_squared())
        .sum();
    for step in 0..steps {
        if step == 100 {
            s.collisions = 0;
        }
        k.step(&mut s, dt, &vec![Vec3::zeros(); n], |_, _| false, &mut log)
            .unwrap();
        log.clear();
    }
    let ke1: f64 = (0..n)
        .map(|i| 0.5 * s.mass[i] * s.kin[i].v.norm_squared())
        .sum();
    let ratio = s.collisions as f64 / hard.collisions as f64;
    eprintln!(
        "collisions over 30 ms: soft {} vs hard {} (ratio {ratio:.4}); soft kinetic energy {ke0:.4e} → {ke1:.4e} J",
        s.collisions, hard.collisions
    );
    assert!(hard.collisions > 8000);
    assert!((ratio - 1.0).abs() < 0.05, "ratio {ratio}");
    // elastic springs keep the energy (the overlap's share is tiny)
    assert!((ke1 / ke0 - 1.0).abs() < 0.01);
}

#[test]
#[ignore = "slow: ~40 s, a packed bed settling"]
fn soft_spheres_settle_where_hard_spheres_collapse() {
    // 100 spheres poured into a narrow column with gravity and e = 0.3:
    // a dense packing at rest. Hard spheres pile up collisions without
    // bound (inelastic collapse, stopped with an error); soft spheres
    // settle, and the walls carry the weight.
    let size = Vec3::new(6e-3, 3e-3, 0.03);
    let mut rng = Pcg64::seed_from_u64(2);
    let mut bodies = Vec::new();
    for k in 0..100 {
        let (ix, iy, iz) = (k % 5, (k / 5) % 2, k / 10);
        let x = Vec3::new(
            (ix as f64 + 0.5) * 1.2e-3,
            (iy as f64 + 0.5) * 1.5e-3,
            (iz as f64 + 0.5) * 1.5e-3,
        );
        let v = Vec3::new(
            rng.random_range(-0.05..0.05),
            rng.random_range(-0.05..0.05),
            0.0,
        );
        bodies.push(body(x, v, D));
    }
    let n = bodies.len();
    let (e, mu) = (0.3, 0.3);
    let contact = Contact {
        restitution: e,
        friction: mu,
        tangential_restitution: 0.1,
    };
    let (dt, g) = (1e-4, 9.81);
    let mut hard = HardSpheres::new(size, contact, 0.0, 1000, &bodies);
    let mut log = Vec::new();
    let mut collapsed = None;
    for step in 0..2000 {
        for k in &mut hard.kin {
            k.v.z -= g * dt;
        }
        if let Err(c) = hard.step(dt, |_, _| false, &mut log) {
            collapsed = Some((step, c));
            break;
        }
        log.clear();
    }
    let (step, c) = collapsed.expect("hard spheres should collapse in a settled packing");
    eprintln!("hard spheres: collapse at step {step}: {c}");

    let mut s = boxed(&bodies, size);
    let tc = contact_time_s(K, mass(D) / 2.0);
    let soft_contact = SoftContact {
        spring_n_per_m: K,
        damping_ratio: damping_ratio(e),
        friction: mu,
    };
    let mut k = SoftSpheres::new(soft_contact, tc / 25.0, &s);
    let kick = vec![Vec3::new(0.0, 0.0, -g * dt); n];
    let (steps, tail) = (1500, 300); // 0.15 s: poured, bounced, at rest
    let mut walls0 = [Vec3::zeros(); 6];
    let mut p0 = Vec3::zeros();
    for step in 0..steps {
        if step == steps - tail {
            walls0 = s.wall_impulse;
            p0 = s.momentum();
        }
        k.step(&mut s, dt, &kick, |_, _| false, &mut log).unwrap();
        log.clear();
    }
    let weight = n as f64 * mass(D) * g;
    let t = tail as f64 * dt;
    let per_wall: Vec<f64> = (0..6)
        .map(|w| (s.wall_impulse[w].z - walls0[w].z) / t)
        .collect();
    let walls: f64 = per_wall.iter().sum();
    let dp = s.momentum() - p0;
    let v_max = s.kin.iter().map(|k| k.v.norm()).fold(0.0, f64::max);
    eprintln!(
        "soft spheres over the last {t:.3} s: walls carry {walls:.5e} N (floor {:.5e}), weight {weight:.5e} N, Δp_z/t {:.1e} N, fastest {v_max:.1e} m/s",
        per_wall[4],
        dp.z / t
    );
    // the momentum budget is exact: wall impulses − weight·t = Δp
    assert!((walls - weight - dp.z / t).abs() < 1e-9 * weight);
    // and the packing is at rest: the walls carry the weight
    assert!(
        v_max < 5e-3,
        "the packing should be at rest, fastest {v_max} m/s"
    );
    assert!(
        (walls / weight - 1.0).abs() < 0.01,
        "walls {walls} N, weight {weight} N"
    );
    assert!(per_wall[4] > 0.5 * weight, "the floor carries most of it");
}

#[test]
fn soft_contact_onset_merges_keep_mass_volume_and_momentum() {
    let size = Vec3::new(0.02, 0.02, 0.02);
    let mut bodies = vec![
        body(
            Vec3::new(0.01 - 0.6 * D, 0.01, 0.01),
            Vec3::new(0.5, 0.0, 0.1),
            D,
        ),
        body(
            Vec3::new(0.01 + 0.6 * D, 0.01, 0.01),
            Vec3::new(-0.3, 0.05, 0.0),
            D * 2f64.cbrt(),
        ),
    ];
    bodies[1].mass = mass(D * 2f64.cbrt());
    bodies[1].class = 2;
    let mut s = boxed(&bodies, size);
    let (m0, p0) = (s.mass[0] + s.mass[1], s.momentum());
    let v0: f64 = s.kin.iter().map(|k| k.radius.powi(3)).sum();
    let tc = contact_time_s(K, mass(D) / 2.0);
    let mut k = SoftSpheres::new(soft(0.9, 0.3), tc / 25.0, &s);
    let mut log = Vec::new();
    for _ in 0..5 {
        k.step(&mut s, 1e-4, &[Vec3::zeros(); 2], |_, _| true, &mut log)
            .unwrap();
    }
    assert_eq!(log.len(), 1, "{log:?}");
    assert_eq!(
        log[0].outcome,
        micro_dpm::bed::hard_sphere_step::Outcome::Merged
    );
    assert_eq!((log[0].class_a, log[0].class_b), (1, 2));
    assert_eq!(s.alive_count(), 1);
    let i = s.alive.iter().position(|&a| a).unwrap();
    assert_eq!(s.class[i], 3);
    assert!((s.mass[i] / m0 - 1.0).abs() < 1e-15);
    assert!((s.kin[i].radius.powi(3) / v0 - 1.0).abs() < 1e-14);
    assert!((s.momentum() - p0).norm() < 1e-15 * p0.norm().max(m0));
    assert!(s.smallest_gap() > 0.0);
}
