//! The fluidized bed's gas carries its weight: the time-averaged pressure
//! drop equals the weight of the particles and the gas over the
//! cross-section, and the momentum budgets of both phases close.
//! `cargo test -p micro-dpm --test pressure_drop` selects these.

mod common;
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

/// `scene` run with `seeds` seeds (the scene's and the next ones), side by
/// side on threads.
fn ensemble(scene: &Scene, seeds: u64) -> Vec<Averages> {
    std::thread::scope(|s| {
        let runs: Vec<_> = (0..seeds)
            .map(|k| {
                let mut sc = scene.clone();
                sc.scene.seed += k;
                s.spawn(move || run(&sc))
            })
            .collect();
        runs.into_iter().map(|r| r.join().unwrap()).collect()
    })
}

/// The bed carries its weight, over an ensemble of seeds: the time-averaged
/// pressure drop is the weight over the cross-section within
/// `raw_tolerance`, and the pressure drop less the gas's momentum flux,
/// corrected for the particles' momentum change over the average (a
/// bubbling bed is not quite steady), within 3 % (what is left is carried
/// by the walls). Each holds for the ensemble mean ± 2 standard errors
/// (one trajectory's average scatters by ~1 %: a claim held on one
/// trajectory passed or failed with the build).
fn assert_carries_weight(runs: &[Averages], raw_tolerance: f64) {
    let mut report = String::new();
    for a in runs {
        report += &format!(
            "\n  ΔP = {:.1} Pa, weight/area = {:.1} Pa ({:+.2} %); walls {:.1} Pa, gas momentum flux {:.1} Pa, particle momentum change {:.1} Pa",
            a.pressure_drop,
            a.weight,
            100.0 * (a.pressure_drop - a.weight) / a.weight,
            a.wall_support,
            a.momentum_flux,
            a.particle_momentum_change
        );
    }
    let raw: Vec<f64> = runs
        .iter()
        .map(|a| a.pressure_drop / a.weight - 1.0)
        .collect();
    let corrected: Vec<f64> = runs
        .iter()
        .map(|a| (a.pressure_drop - a.momentum_flux - a.particle_momentum_change) / a.weight - 1.0)
        .collect();
    for (what, xs, tolerance) in [
        ("ΔP", &raw, raw_tolerance),
        ("ΔP corrected", &corrected, 0.03),
    ] {
        common::assert_ensemble_within(what, xs, tolerance, &report);
    }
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

/// 4500 spheres fluidized at 2.4 m/s with frictionless contacts, four
/// seeds, each averaged over 1 s after 1 s of start-up: ΔP = weight/area
/// within 3 % for the ensemble mean ± 2 standard errors. Measured: −1.17 %
/// ± 0.58 % (the seeds −1.76, −1.99, +0.56, −1.50 %; walls 3.5–7.1 Pa, gas
/// momentum flux −2 Pa, the bed's momentum change −3.7 to +4.6 Pa of
/// 386.8 Pa), corrected −0.44 % ± 0.17 %.
#[test]
#[ignore = "slow: ~340 s, the study bed simulated for seconds"]
fn the_time_averaged_pressure_drop_equals_the_weight() {
    let mut s = scene("tests/data/pressure-drop.toml");
    s.time.end_s = 2.0;
    assert_carries_weight(&ensemble(&s, 4), 0.03);
}

/// The mini bed (friction 0.3, so the walls carry ~5 % of the weight):
/// the particles' drag, pressure force, gravity and wall impulses add to
/// their momentum change exactly (to round-off: contacts cancel pair by
/// pair), that change is small over 0.5 s (the bed is steady on average:
/// within 5 % of the weight), and the gas's pressure drop equals the drag
/// and pressure force it exerts plus its own weight and momentum flux
/// within 2 %.
#[test]
#[ignore = "slow: ~20 s, a bed simulated"]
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
/// diameter, frictionless so the walls carry little), three seeds, each
/// averaged over 1 s after 0.5 s of start-up. Here the jet entering the
/// dense bottom layer decelerates: the gas's momentum flux takes −1.4 % off
/// the pressure drop at the lowest cell centre and the bottom wall carries
/// 2 %. So ΔP is the weight within 5 %, and corrected as in the pseudo-3D
/// bed within 3 %, each for the ensemble mean ± 2 standard errors; each
/// seed's particle budget closes to round-off and its gas's within 2 % of
/// the weight. Measured: ΔP −3.98 % ± 0.04 % (240.4–240.7 Pa against
/// 250.6 Pa; flux −3.4 Pa, walls 5.2–5.5 Pa), corrected −1.86 % ± 0.02 %:
/// this bed's deficit is the walls' and the jet's, the same for every seed.
#[test]
#[ignore = "slow: ~70 s, a 3D bed simulated for a second"]
fn the_3d_bed_carries_its_weight_and_its_budgets_close() {
    let mut s = scene("../scenes/bed3d-mini.toml");
    s.time.statistics_from_s = 0.5;
    s.time.end_s = 1.5;
    s.bed.as_mut().unwrap().aggregation_probability = 0.0;
    s.contact.as_mut().unwrap().friction = 0.0;
    let runs = ensemble(&s, 3);
    assert_carries_weight(&runs, 0.05);
    for a in &runs {
        assert_budgets_close(a);
    }
}

/// The gas is modelled at constant density (docs/model.md §2.1): at the
/// bottom of a bed with a 1.5 kPa pressure drop the ideal-gas density is
/// 1.5 % above the top's. Run through the gas code, the mini bed with its
/// density and with it 1.5 % higher, from the same packed start over its
/// first 0.05 s (the bed lifting off, before the trajectories part), for
/// both drag laws: the drag impulse on the particles and the mean pressure
/// drop move by less than 1.5 % (density enters the drag only through
/// Re's inertial part, the gas's own momentum only through its small
/// weight and flux), and both rise (the inertial drag grows with ρ; a gas
/// code that dropped ρ would give no change at all). Measured: Ergun/Wen–Yu
/// +0.91 % and +0.88 %, Beetstra +0.76 % and +0.58 %.
#[test]
fn a_one_and_a_half_percent_denser_gas_moves_the_drag_and_pressure_drop_less() {
    use schemas::scene::DragChoice;
    let run = |drag: DragChoice, factor: f64| {
        let mut s = scene("../scenes/pseudo3d-mini.toml");
        let b = s.bed.as_mut().unwrap();
        b.aggregation_probability = 0.0;
        b.drag = drag;
        b.gas_density_kg_m3 *= factor;
        let mut bed = Bed::new(BedParams::from_scene(&s).unwrap()).unwrap();
        let steps = (0.05 / bed.params.dt_s).round() as u64;
        let mut dp = 0.0;
        for _ in 0..steps {
            bed.flow_step(false).unwrap();
            dp += bed.gas.bottom_pressure();
        }
        (bed.impulse_drag_z, dp / steps as f64)
    };
    for drag in [DragChoice::ErgunWenYu, DragChoice::Beetstra] {
        let (drag0, dp0) = run(drag, 1.0);
        let (drag1, dp1) = run(drag, 1.015);
        let (d_drag, d_dp) = (drag1 / drag0 - 1.0, dp1 / dp0 - 1.0);
        eprintln!("{drag:?}: drag impulse {d_drag:+.4e}, pressure drop {d_dp:+.4e}");
        for (what, d) in [("drag impulse", d_drag), ("pressure drop", d_dp)] {
            assert!(d.abs() < 0.015, "{drag:?}: the {what} moved {d:+.3e}");
            assert!(d > 0.0, "{drag:?}: the {what} did not rise ({d:+.3e})");
        }
    }
}
