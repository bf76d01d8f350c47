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

/// The study's 3D bed is its §5.4 bed (10 × 5 × 60 cm) with the diameter
/// its 3D table's solids volumes fit: N0 = 15000 in 5 classes of equal
/// number hold 3.68e-4 m³ of glass (Σ i N_i V0, V0 = π d0³/6, d0 = 2.5 mm);
/// every criterion and class count is there, and the appendix bed is a
/// variant of its own.
#[test]
fn the_3d_bed_is_the_studys_section_5_4_bed() {
    let files: std::collections::BTreeMap<String, String> = scene_files().into_iter().collect();
    let scene = |name: &str| {
        let text = files
            .get(&format!("{name}.toml"))
            .unwrap_or_else(|| panic!("{name}.toml is not generated"));
        Scene::from_toml(name, text).unwrap()
    };
    let s = scene("bed3d-n15000-i5-equal-number");
    let bed = s.bed.as_ref().unwrap();
    assert_eq!((bed.width_m, bed.depth_m, bed.height_m), (0.10, 0.05, 0.60));
    let solids: f64 = s
        .particles
        .initial_counts
        .iter()
        .enumerate()
        .map(|(k, &n)| n as f64 * (k + 1) as f64 * s.v0_m3())
        .sum();
    assert!((solids / 3.68e-4 - 1.0).abs() < 1e-3, "{solids:e} m³");
    for criterion in [
        "equal-number",
        "equal-length",
        "equal-surface",
        "equal-volume",
    ] {
        for classes in [5, 10, 15] {
            let s = scene(&format!("bed3d-n15000-i{classes}-{criterion}"));
            assert_eq!(s.particles.initial_counts.iter().sum::<u64>(), 15000);
            assert_eq!(s.particles.smallest_diameter_m, 2.5e-3);
        }
    }
    let a = scene("bed3d-appendix-n15000-i10-equal-number");
    let bed = a.bed.as_ref().unwrap();
    assert_eq!((bed.width_m, bed.depth_m, bed.height_m), (0.10, 0.10, 0.30));
    assert_eq!(a.particles.smallest_diameter_m, 1.8e-3);
}
