//! `scenes/every-key.toml` writes out every scene key with its default:
//! each line marked "default" can be dropped without changing the scene
//! (so the default it states is the program's), each marked "required"
//! cannot (the error names the key), each commented-out key parses where
//! the file says it goes, and the file is the mini bed but for its name.

use schemas::scene::Scene;

fn repo(path: &str) -> String {
    std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("..")
            .join(path),
    )
    .unwrap()
}

#[test]
fn every_key_scene_states_the_programs_defaults() {
    let text = repo("scenes/every-key.toml");
    let full = Scene::from_toml("every-key", &text).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let (mut defaults, mut required) = (0, 0);
    for (k, line) in lines.iter().enumerate() {
        let Some((key, rest)) = line.split_once(" = ") else {
            continue;
        };
        if key.starts_with('#') || key.starts_with('[') {
            continue;
        }
        let without: String = lines
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != k)
            .map(|(_, l)| format!("{l}\n"))
            .collect();
        let key = key.trim();
        let comment = rest.split_once('#').map_or("", |c| c.1.trim());
        if comment.starts_with("required") {
            required += 1;
            let err = Scene::from_toml("every-key", &without).unwrap_err();
            assert!(
                err.message.contains(key),
                "without the required `{key}` the error should name it: {}",
                err.message
            );
        } else {
            let stated = comment.strip_prefix("default ").unwrap_or_else(|| {
                panic!(
                    "line {}: `{key}` says neither default nor required: {line}",
                    k + 1
                )
            });
            defaults += 1;
            // the stated default: a quoted word, or a number up to the
            // first space, colon or semicolon
            let stated = if let Some(q) = stated.strip_prefix('"') {
                format!("\"{}\"", q.split('"').next().unwrap())
            } else {
                stated
                    .split([' ', ':', ';', ','])
                    .next()
                    .unwrap()
                    .to_owned()
            };
            let value = rest.split('#').next().unwrap().trim();
            // a float key written with a point keeps one
            let stated = if value.contains('.') && stated.parse::<i64>().is_ok() {
                format!("{stated}.0")
            } else {
                stated
            };
            let dropped = Scene::from_toml("every-key", &without)
                .unwrap_or_else(|e| panic!("without `{key}`: {}", e.message));
            let at_default: String = lines
                .iter()
                .enumerate()
                .map(|(i, l)| {
                    if i == k {
                        format!("{key} = {stated}\n")
                    } else {
                        format!("{l}\n")
                    }
                })
                .collect();
            let stated_scene = Scene::from_toml("every-key", &at_default)
                .unwrap_or_else(|e| panic!("`{key} = {stated}`: {}", e.message));
            assert_eq!(
                dropped, stated_scene,
                "`{key}`: the program's default is not the stated {stated}"
            );
        }
    }
    assert!(
        defaults >= 30 && required >= 10,
        "{defaults} defaults, {required} required"
    );

    // no key missing: each table's keys, as the parser lists them when it
    // meets an unknown one, are all in the file (some commented out)
    for table in [
        "scene",
        "time",
        "particles",
        "well_mixed",
        "bed",
        "contact",
        "macro",
        "coupler",
    ] {
        let probe = format!("{text}\n[{table}]\nzzz_not_a_key = 1\n");
        // a table given twice is an error of its own: put the probe in the
        // existing table instead
        let probe = if text.contains(&format!("\n[{table}]")) {
            text.replacen(
                &format!("\n[{table}]"),
                &format!("\n[{table}]\nzzz_not_a_key = 1"),
                1,
            )
        } else {
            probe
        };
        let err = Scene::from_toml("probe", &probe).unwrap_err().message;
        let expected = err
            .split("expected one of ")
            .nth(1)
            .unwrap_or_else(|| panic!("[{table}]: no key list in {err}"));
        let keys: Vec<&str> = expected.split('`').skip(1).step_by(2).collect();
        assert!(!keys.is_empty(), "[{table}]: {err}");
        for key in keys {
            let written = text.lines().any(|l| {
                let l = l.trim_start_matches("# ");
                l.starts_with(&format!("{key} = "))
            });
            assert!(written, "[{table}] `{key}` is not in scenes/every-key.toml");
        }
    }

    // the commented-out alternatives parse in their place
    let criterion = text
        .replace("initial_counts = [500, 500, 500]", "")
        .replace(
            "# criterion = \"equal-number\"",
            "criterion = \"equal-number\"",
        )
        .replace("# n0 = 1500", "n0 = 1500")
        .replace("# classes = 3", "classes = 3");
    let c = Scene::from_toml("every-key", &criterion).unwrap();
    assert_eq!(c.particles.initial_counts, vec![500, 500, 500]);

    // the mini bed, but for its name and the keys it leaves to defaults
    let mut mini = Scene::from_toml("mini", &repo("scenes/pseudo3d-mini.toml")).unwrap();
    mini.scene.name = full.scene.name.clone();
    assert_eq!(mini, full);
}
