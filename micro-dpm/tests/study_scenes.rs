//! The committed pseudo-3D scene files are exactly what
//! `micro-dpm scenes` makes, and every one of them parses.

use micro_dpm::study_scenes::scene_files;
use schemas::scene::Scene;

#[test]
fn committed_scenes_match_the_generator_and_parse() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes");
    let files = scene_files();
    assert!(files.len() >= 36 + 1 + 5 + 1 + 2, "{}", files.len());
    for (name, text) in files {
        let path = dir.join(&name);
        let committed = std::fs::read_to_string(&path).unwrap_or_else(|e| {
            panic!(
                "{}: {e}; run `micro-dpm scenes --out scenes`",
                path.display()
            )
        });
        assert_eq!(
            committed, text,
            "{name} differs from the generator; run `micro-dpm scenes --out scenes`"
        );
        let scene = Scene::from_toml(&name, &text).unwrap_or_else(|e| panic!("{e}"));
        let n: u64 = scene.particles.initial_counts.iter().sum();
        assert!(n >= 5000, "{name}: {n}");
    }
}

/// The generated scene files, by file name.
fn generated() -> std::collections::BTreeMap<String, String> {
    scene_files().into_iter().collect()
}

/// The generated scene `name`, parsed.
fn scene_of(files: &std::collections::BTreeMap<String, String>, name: &str) -> Scene {
    let text = files
        .get(&format!("{name}.toml"))
        .unwrap_or_else(|| panic!("{name}.toml is not generated"));
    Scene::from_toml(name, text).unwrap()
}

/// The study's 3D bed is its §5.4 bed as its text gives it (10 × 5 × 60
/// cm, d0 = 1 mm); the diameter its 3D table's solids volumes fit is the
/// variant `-d2.5mm` (N0 = 15000 in 5 classes of equal number hold 3.68e-4
/// m³ of glass: Σ i N_i V0, V0 = π d0³/6, d0 = 2.5 mm); every criterion and
/// class count is there in both, differing in d0 alone; the appendix bed
/// is a variant of its own.
#[test]
fn the_3d_bed_is_the_studys_section_5_4_bed() {
    let files = generated();
    let scene = |name: &str| scene_of(&files, name);
    let solids = |s: &Scene| -> f64 {
        s.particles
            .initial_counts
            .iter()
            .enumerate()
            .map(|(k, &n)| n as f64 * (k + 1) as f64 * s.v0_m3())
            .sum()
    };
    let variant = scene("bed3d-n15000-i5-equal-number-d2.5mm");
    assert!(
        (solids(&variant) / 3.68e-4 - 1.0).abs() < 1e-3,
        "{:e} m³",
        solids(&variant)
    );
    for criterion in [
        "equal-number",
        "equal-length",
        "equal-surface",
        "equal-volume",
    ] {
        for classes in [5, 10, 15] {
            let name = format!("bed3d-n15000-i{classes}-{criterion}");
            let (s, v) = (scene(&name), scene(&format!("{name}-d2.5mm")));
            for (s, d0) in [(&s, 1.0e-3), (&v, 2.5e-3)] {
                let bed = s.bed.as_ref().unwrap();
                assert_eq!((bed.width_m, bed.depth_m, bed.height_m), (0.10, 0.05, 0.60));
                assert_eq!(s.particles.initial_counts.iter().sum::<u64>(), 15000);
                assert_eq!(s.particles.smallest_diameter_m, d0, "{name}");
            }
            // the same start and bed but the diameter
            assert_eq!(s.particles.initial_counts, v.particles.initial_counts);
            assert_eq!(s.bed, v.bed);
            assert_eq!(s.contact, v.contact);
        }
    }
    let a = scene("bed3d-appendix-n15000-i10-equal-number");
    let bed = a.bed.as_ref().unwrap();
    assert_eq!((bed.width_m, bed.depth_m, bed.height_m), (0.10, 0.10, 0.30));
    assert_eq!(a.particles.smallest_diameter_m, 1.8e-3);
}

/// The diameter series is one start with the smallest diameter raised
/// (the study's §5.3), its solids volumes 1.147e-5 m³ × (d0 / 1 mm)³ as
/// the study prints them (to half a unit in the printed value's fourth
/// digit, 4.4e-4 of it); the 1 mm row is the catalogue's.
#[test]
fn the_diameter_series_raises_the_diameter_of_one_start() {
    let files = generated();
    let scene = |name: &str| scene_of(&files, name);
    let base = scene("pseudo3d-n10000-i5-equal-volume");
    for (tag, d0_mm) in [
        ("", 1.0),
        ("-d1.2mm", 1.2),
        ("-d1.4mm", 1.4),
        ("-d1.6mm", 1.6),
        ("-d1.8mm", 1.8),
        ("-d2.0mm", 2.0),
    ] {
        let s = scene(&format!("pseudo3d-n10000-i5-equal-volume{tag}"));
        assert_eq!(
            s.particles.initial_counts, base.particles.initial_counts,
            "{tag}"
        );
        assert_eq!(s.bed, base.bed, "{tag}");
        assert!(
            (s.particles.smallest_diameter_m - d0_mm * 1e-3).abs() < 1e-15,
            "{tag}: {}",
            s.particles.smallest_diameter_m
        );
        let solids: f64 = s
            .particles
            .initial_counts
            .iter()
            .enumerate()
            .map(|(k, &n)| n as f64 * (k + 1) as f64 * s.v0_m3())
            .sum();
        let printed = 1.147e-5 * d0_mm * d0_mm * d0_mm;
        assert!(
            (solids / printed - 1.0).abs() < 0.0005 / 1.147,
            "{tag}: {solids:e} against {printed:e}"
        );
    }
}

/// The study scenes take the set-up the screen chose (docs/results/study,
/// "The set-up screen"): the contact parameters of the study's table (e =
/// 0.98, friction 0.09, β0 0.1) and elastic, specular walls. The screen's
/// four set-ups are named in full on each of its corners and differ from
/// the catalogue's row in the walls and the contact alone; the one that is
/// the default is the catalogue's row but for its name and comment.
#[test]
fn the_study_scenes_take_the_screens_set_up() {
    use schemas::bed_spec::WallContact;
    let files = generated();
    let scene = |name: &str| scene_of(&files, name);
    let contact = |s: &Scene| {
        let c = s.contact.as_ref().unwrap();
        (c.restitution, c.friction, c.tangential_restitution, c.wall)
    };
    let table = (0.98, 0.09, 0.1);
    let text = (0.97, 0.3, 0.1);
    for name in [
        "pseudo3d-n5000-i5-equal-number",
        "pseudo3d-n15000-i15-equal-volume",
        "pseudo3d-n10000-i5-equal-volume-d2.0mm",
        "pseudo3d-aggregation-n15000-i10-equal-number",
        "bed3d-n15000-i10-equal-surface",
        "bed3d-n15000-i10-equal-surface-d2.5mm",
    ] {
        assert_eq!(
            contact(&scene(name)),
            (table.0, table.1, table.2, WallContact::Elastic),
            "{name}"
        );
    }
    for n0 in [5000, 15000] {
        for criterion in ["equal-number", "equal-volume"] {
            let base = format!("pseudo3d-n{n0}-i10-{criterion}");
            let row = scene(&base);
            for (walls, wall, contact_name, (e, mu, b0)) in [
                ("particle", WallContact::Particle, "text", text),
                ("elastic", WallContact::Elastic, "text", text),
                ("particle", WallContact::Particle, "table", table),
                ("elastic", WallContact::Elastic, "table", table),
            ] {
                let name = format!("{base}-{walls}-walls-{contact_name}-contact");
                let s = scene(&name);
                assert_eq!(contact(&s), (e, mu, b0, wall), "{name}");
                assert_eq!(s.particles, row.particles, "{name}");
                assert_eq!(s.bed, row.bed, "{name}");
                assert_eq!(s.time, row.time, "{name}");
                assert_eq!(s.scene.seed, row.scene.seed, "{name}");
            }
            // the default's screen scene is the row's text but for the
            // name and the first comment line
            let strip = |t: &str, name: &str| {
                t.lines()
                    .skip(1)
                    .map(|l| l.replace(name, "NAME"))
                    .collect::<Vec<_>>()
                    .join("\n")
            };
            let chosen = format!("{base}-elastic-walls-table-contact");
            assert_eq!(
                strip(&files[&format!("{chosen}.toml")], &chosen),
                strip(&files[&format!("{base}.toml")], &base),
                "{chosen}"
            );
        }
    }
}

/// The aggregation runs, which users record and open in Foxglove, write
/// particle snapshots ten a simulated second; the collision-statistics
/// runs (the catalogue's rows, which a table does not record) none.
#[test]
fn the_aggregation_runs_write_snapshots_and_the_statistics_runs_none() {
    let files = generated();
    let mut aggregation = 0;
    for name in files.keys() {
        let name = name.trim_end_matches(".toml");
        let every = scene_of(&files, name).bed.unwrap().snapshot_every_s;
        if name.contains("-aggregation-") {
            aggregation += 1;
            assert_eq!(every, 0.1, "{name}");
        } else {
            assert_eq!(every, 0.0, "{name}");
        }
    }
    assert_eq!(aggregation, 12);
}

/// The runs that feed the efficiency chosen by AICc are their aggregation
/// run but for name, seed and `coupler.k0_size = "auto"`; the equal-number
/// one has three seeds, each its own, and the seed runs are the first one
/// but for name and seed (what `coupler refeed --seed-runs` takes).
#[test]
fn the_auto_feed_runs_are_their_aggregation_runs_with_seeds_of_their_own() {
    use schemas::scene::K0Size;
    let files = generated();
    let mut seeds = Vec::new();
    for (criterion, copies) in [("equal-number", 3), ("equal-volume", 1)] {
        let base_name = format!("pseudo3d-aggregation-n15000-i10-{criterion}");
        let base = scene_of(&files, &base_name);
        assert_eq!(base.coupler.k0_size, K0Size::Constant);
        let first = scene_of(&files, &format!("{base_name}-auto"));
        for k in 0..copies {
            let suffix = if k == 0 {
                String::new()
            } else {
                format!("-seed{}", k + 1)
            };
            let name = format!("{base_name}-auto{suffix}");
            let s = scene_of(&files, &name);
            assert_eq!(s.scene.name, name);
            assert_eq!(s.coupler.k0_size, K0Size::Auto, "{name}");
            assert_eq!(s.scene.seed, base.scene.seed + k, "{name}");
            seeds.push(s.scene.seed);
            let mut as_base = s.clone();
            as_base.scene.name.clone_from(&base.scene.name);
            as_base.scene.seed = base.scene.seed;
            as_base.coupler.k0_size = K0Size::Constant;
            assert_eq!(as_base, base, "{name}");
            let mut as_first = s.clone();
            as_first.scene.name.clone_from(&first.scene.name);
            as_first.scene.seed = first.scene.seed;
            assert_eq!(as_first, first, "{name}");
        }
    }
    seeds.sort();
    seeds.dedup();
    assert_eq!(seeds.len(), 3, "{seeds:?}");
}
