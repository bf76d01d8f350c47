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
