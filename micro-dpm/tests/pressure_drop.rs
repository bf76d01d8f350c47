//! The fluidized bed's gas carries its weight: the time-averaged pressure
//! drop equals the weight of the particles and the gas over the
//! cross-section, and the momentum budgets of both phases close.
//! `cargo test -p micro-dpm --test pressure_drop` selects these.

use micro_dpm::bed::{Bed, BedParams};
use schemas::scene::Scene;

struct Averages {
    pressure_drop: f64,
    weight: f64,
    wall_support: f64,
    momentum_flux: f64,
    drag: f64,
    pressure_force: f64,
    gravity: f64,
    /// The particles' vertical momentum change over the average, per time
    /// and area, Pa.
    particle_momentum_change: f64,
}

/// Runs `scene` to its end and averages over [statistics_from_s, end_s].
fn run(scene: &Scene) -> Averages {
    let mut bed = Bed::new(BedParams::from_scene(scene).unwrap()).unwrap();
    bed.advance_to(scene.time.statistics_from_s, false).unwrap();
    let area = bed.params.size.x * bed.params.size.y;
    let wall_z = |b: &Bed| b.spheres.wall_impulse.iter().map(|j| j.z).sum::<f64>();
    let start = (
        wall_z(&bed),
        bed.impulse_drag_z,
        bed.impulse_pressure_z,
        bed.impulse_gravity_z,
        bed.spheres.momentum().z,
    );
    let steps =
        ((scene.time.end_s - scene.time.statistics_from_s) / bed.params.dt_s).round() as u64;
    let (mut dp, mut flux) = (0.0, 0.0);
    for _ in 0..steps {
        bed.flow_step(false).unwrap();
        dp += bed.gas.bottom_pressure();
        flux += bed.gas.momentum_flux_pa();
    }
    let per_pa = 1.0 / (steps as f64 * bed.params.dt_s * area);
    Averages {
        pressure_drop: dp / steps as f64,
        weight: bed.weight_per_area_pa(),
        wall_support: (wall_z(&bed) - start.0) * per_pa,
        momentum_flux: flux / steps as f64,
        drag: (bed.impulse_drag_z - start.1) * per_pa,
        pressure_force: (bed.impulse_pressure_z - start.2) * per_pa,
        gravity: (bed.impulse_gravity_z - start.3) * per_pa,
        particle_momentum_change: (bed.spheres.momentum().z - start.4) * per_pa,
    }
}

fn scene(path: &str) -> Scene {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
    Scene::from_file(&p).unwrap()
}

/// The bed carries its weight: the time-averaged pressure drop is the
/// weight over the cross-section within `raw_tolerance`, and the pressure
/// drop less the gas's momentum flux, corrected for the particles'
/// momentum change over the window (a window of a bubbling bed is not
/// quite steady), within 3 % (what is left is carried by the walls).
fn assert_carries_weight(a: &Averages, raw_tolerance: f64) {
    let report = format!(
        "ΔP = {:.1} Pa, weight/area = {:.1} Pa ({:+.1} %); walls {:.1} Pa, gas momentum flux {:.1} Pa, particle momentum change {:.1} Pa",
        a.pressure_drop,
        a.weight,
        100.0 * (a.pressure_drop - a.weight) / a.weight,
        a.wall_support,
        a.momentum_flux,
        a.particle_momentum_change
    );
    let by_particles = a.pressure_drop - a.momentum_flux - a.particle_momentum_change;
    assert!(
        (by_particles - a.weight).abs() < 0.03 * a.weight,
        "{report}"
    );
    assert!(
        (a.pressure_drop - a.weight).abs() < raw_tolerance * a.weight,
        "{report}"
    );
}

/// The particles' drag, pressure force, gravity and wall impulses add to
/// their momentum change exactly (to round-off: contacts cancel pair by
/// pair), and the gas's pressure drop equals the drag and pressure force it
/// exerts plus its own weight and momentum flux within 2 % of the weight.
/// Returns the particles' net force per area, Pa.
fn assert_budgets_close(a: &Averages) -> f64 {
    let particles = a.drag + a.pressure_force + a.gravity + a.wall_support;
    assert!(
        (particles - a.particle_momentum_change).abs() < 1e-9 * a.weight,
        "particle budget {particles:.6} Pa against a momentum change of {:.6} Pa",
        a.particle_momentum_change
    );
    let gas_weight = a.weight + a.gravity; // weight/area includes the gas
    let gas = a.drag + a.pressure_force + gas_weight + a.momentum_flux;
    assert!(
        (a.pressure_drop - gas).abs() < 0.02 * a.weight,
        "ΔP {:.1} Pa vs drag {:.1} + pressure {:.1} + gas weight {:.2} + flux {:.1} = {gas:.1} Pa",
        a.pressure_drop,
        a.drag,
        a.pressure_force,
        gas_weight,
        a.momentum_flux
    );
    particles
}

/// 4500 spheres fluidized at 2.4 m/s with frictionless contacts, averaged
/// over 2 s after 1 s of start-up: ΔP = weight/area within 3 % (measured:
/// 380.6 Pa against 386.8 Pa, −1.6 %; walls 4.3 Pa, gas momentum flux
/// −1.9 Pa, the bed's momentum change −3.0 Pa). Averaged over 1 s the
/// same bed gave −1.2 % with one build's trajectory and −3.1 % with
/// another's: a bubbling bed needs the longer average.
#[test]
fn the_time_averaged_pressure_drop_equals_the_weight() {
    let a = run(&scene("tests/data/pressure-drop.toml"));
    assert_carries_weight(&a, 0.03);
}

/// The mini bed (friction 0.3, so the walls carry ~5 % of the weight):
/// the particles' drag, pressure force, gravity and wall impulses add to
/// their momentum change exactly (to round-off: contacts cancel pair by
/// pair), that change is small over 0.5 s (the bed is steady on average:
/// within 5 % of the weight), and the gas's pressure drop equals the drag
/// and pressure force it exerts plus its own weight and momentum flux
/// within 2 %.
#[test]
fn the_momentum_budgets_of_both_phases_close() {
    let mut s = scene("../scenes/pseudo3d-mini.toml");
    s.time.statistics_from_s = 0.5;
    s.time.end_s = 1.0;
    s.bed.as_mut().unwrap().aggregation_probability = 0.0;
    let a = run(&s);
    let particles = assert_budgets_close(&a);
    assert!(
        particles.abs() < 0.05 * a.weight,
        "particle budget {particles:.2} Pa of {:.1}",
        a.weight
    );
    assert!(a.wall_support > 0.0, "{}", a.wall_support);
}

/// The 3D bed (gas in 3D, 1500 spheres of the 3D bed's 1.8 mm class
/// diameter, frictionless so the walls carry little), averaged over 2 s
/// after 0.5 s of start-up. Here the jet entering the dense bottom layer
/// decelerates: the gas's momentum flux takes −1.4 % off the pressure
/// drop at the lowest cell centre and the bottom wall carries 2 % (measured:
/// ΔP 242.5 Pa, flux −3.4 Pa, walls 5.1 Pa, weight/area 250.6 Pa, −3.2 %).
/// So ΔP is the weight within 5 %, and corrected as in the pseudo-3D bed
/// within 3 %; the particles' budget closes to round-off and the gas's
/// within 2 % of the weight.
#[test]
fn the_3d_bed_carries_its_weight_and_its_budgets_close() {
    let mut s = scene("../scenes/bed3d-mini.toml");
    s.time.statistics_from_s = 0.5;
    s.time.end_s = 2.5;
    s.bed.as_mut().unwrap().aggregation_probability = 0.0;
    s.contact.as_mut().unwrap().friction = 0.0;
    let a = run(&s);
    assert_carries_weight(&a, 0.05);
    assert_budgets_close(&a);
}
