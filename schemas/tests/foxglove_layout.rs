//! docs/foxglove/layout.json is consistent with what a recording holds:
//! every panel in the layout tree is configured (and every configured one
//! placed), every topic it names is a channel, every plotted message path
//! exists in its channel's JSON schema, and every field the 3D panels
//! colour by is a field of the messages on that topic.

use schemas::foxglove::{ParticlePoint, collision_grid, gas_grid, particle_cloud};
use schemas::messages::{ClassCount, PairCount, StatsWindow};
use schemas::topics::{CHANNELS, COLLISION_GRID, GAS, PARTICLES};
use serde_json::Value;

fn layout() -> Value {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/foxglove/layout.json");
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// Does `path` (fields separated by '.', `[k]`/`[:]` indexing arrays)
/// exist in the JSON schema `schema`?
fn has_path(schema: &Value, path: &str) -> bool {
    let mut at = schema;
    for part in path.split('.') {
        let (name, indexed) = match part.find('[') {
            Some(k) => (&part[..k], true),
            None => (part, false),
        };
        let Some(next) = at.get("properties").and_then(|p| p.get(name)) else {
            return false;
        };
        at = next;
        if indexed {
            let Some(items) = at.get("items") else {
                return false;
            };
            // fixed-length arrays (tuples) list their items
            at = if let Some(first) = items.as_array().and_then(|a| a.first()) {
                first
            } else {
                items
            };
        }
    }
    true
}

fn field_names(data_fields: &[schemas::foxglove::PackedElementField]) -> Vec<String> {
    data_fields.iter().map(|f| f.name.clone()).collect()
}

/// A window of 3 collisions between classes i and j, with `counts` at
/// both ends.
fn window_of(i: u32, j: u32, counts: Vec<ClassCount>) -> StatsWindow {
    StatsWindow {
        window: 0,
        t0_s: 0.0,
        t1_s: 1.0,
        counts_t0: counts.clone(),
        merges: vec![],
        pairs: vec![PairCount {
            i,
            j,
            collisions: 3,
            aggregations: 0,
            refusals: 0,
        }],
        counts_t1: counts,
        bed_volume_m3: 1.0,
        mean_bed_height_m: 1.0,
        pressure_drop_pa: 0.0,
        events: 0,
        wall_s: 0.0,
        cpu_s: 0.0,
    }
}

#[test]
fn the_foxglove_layout_matches_the_channels() {
    let l = layout();
    let config = l["configById"].as_object().unwrap();
    let mut ids = schemas::foxglove_layout::placed(&l["layout"]);
    let mut configured: Vec<String> = config.keys().cloned().collect();
    ids.sort();
    configured.sort();
    assert_eq!(ids, configured, "placed panels vs configured panels");
    for kind in ["3D", "Plot", "RawMessages", "RosOut"] {
        assert!(
            ids.iter().any(|id| id.starts_with(&format!("{kind}!"))),
            "no {kind} panel"
        );
    }
    // a panel id is `<type>!<name>`, the type one of the app's built-in
    // panels (Foxglove's and Lichtblick's panel catalogue,
    // packages/suite-base/src/panels/index.ts); the Log panel's type is
    // `RosOut`, and an unknown type opens as an empty placeholder
    const PANEL_TYPES: [&str; 6] = [
        "3D",
        "Plot",
        "RawMessages",
        "RosOut",
        "Table",
        "StateTransitions",
    ];
    for id in &ids {
        let kind = id.split('!').next().unwrap();
        assert!(
            PANEL_TYPES.contains(&kind),
            "{id}: `{kind}` is not a built-in panel type"
        );
    }

    // a panel's title is the config key the app reads for it
    // (PANEL_TITLE_CONFIG_KEY = "foxglovePanelTitle" in Foxglove's
    // studio-base util/layout.ts, "lichtblickPanelTitle" in Lichtblick's
    // suite-base util/layout.ts): both, the same; "title" is not read,
    // and the panel would show its type's name
    for (id, c) in config {
        assert!(
            c.get("title").is_none(),
            "{id}: `title` is not a key the app reads"
        );
        if id.starts_with("Plot!") || id.starts_with("3D!") {
            assert!(
                c["foxglovePanelTitle"]
                    .as_str()
                    .is_some_and(|t| !t.is_empty()),
                "{id}: no foxglovePanelTitle"
            );
        }
        if let Some(t) = c.get("foxglovePanelTitle") {
            assert_eq!(
                c.get("lichtblickPanelTitle"),
                Some(t),
                "{id}: Lichtblick reads lichtblickPanelTitle: give it the same title"
            );
        }
    }
    // the cameras as the app places them (CameraStateSettings.ts,
    // #updateCameras): the view is centred on `targetOffset` in the
    // followed frame (`target` is not read for it); an orthographic
    // camera (perspective false) always looks straight down −z, so the
    // bed's front view needs a perspective camera at phi = 90° (on the
    // horizon), theta 0 (from −y, z up)
    let camera = |id: &str| &config[id]["cameraState"];
    let bed = camera("3D!bed");
    assert_eq!(
        bed["perspective"], true,
        "the bed from the front needs perspective"
    );
    assert_eq!(bed["phi"].as_f64(), Some(90.0));
    assert_eq!(bed["thetaOffset"].as_f64(), Some(0.0));
    let offset = |c: &Value| -> Vec<f64> {
        c["targetOffset"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect()
    };
    // the study's pseudo-3D bed, 0.10 × 0.01 × 0.30 m: its middle
    assert_eq!(offset(bed), [0.05, 0.005, 0.15]);
    // the bed's height fills the view: 2 d tan(fovy / 2) ≥ 0.30 m
    let (d, fovy) = (
        bed["distance"].as_f64().unwrap(),
        bed["fovy"].as_f64().unwrap(),
    );
    assert!(2.0 * d * (fovy.to_radians() / 2.0).tan() >= 0.30);
    // the collision grid (COLLISION_GRID_SIDE wide from the origin, its
    // cells 1/n of that whatever the classes n, seen from above): centred,
    // and the whole of it in the view as aggregation grows it
    let grid = camera("3D!collisions");
    assert_eq!(grid["perspective"], false);
    let side = schemas::foxglove::COLLISION_GRID_SIDE;
    assert_eq!(offset(grid), [side / 2.0, side / 2.0, 0.0]);
    let (d, fovy) = (
        grid["distance"].as_f64().unwrap(),
        grid["fovy"].as_f64().unwrap(),
    );
    assert!(2.0 * d * (fovy.to_radians() / 2.0).tan() >= side);
    for classes in [10u32, 47] {
        let w = window_of(1, classes, vec![]);
        let g = collision_grid(&w, 0);
        assert!(
            (g.column_count as f64 * g.cell_size.x - side).abs() < 1e-12,
            "{classes} classes: the grid leaves the view"
        );
    }

    let schema_of = |topic: &str| {
        let c = CHANNELS.iter().find(|c| c.topic == topic);
        (c.map(|c| (c.json_schema)())).unwrap_or_else(|| panic!("{topic} is not a channel"))
    };
    // the path check can fail
    let kernel = schema_of("/coupler/kernel");
    assert!(has_path(&kernel, "k0.coefficients[0]") && has_path(&kernel, "eta_ci95.lo"));
    assert!(!has_path(&kernel, "eta_ci95.mid") && !has_path(&kernel, "eta"));
    // the fields the 3D panels can colour by, from the messages themselves
    let window = window_of(1, 1, vec![ClassCount { class: 1, count: 2 }]);
    let point = ParticlePoint {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        class: 1.0,
        diameter: 1e-3,
    };
    let colourable = |topic: &str| -> Vec<String> {
        if topic == PARTICLES.name {
            field_names(&particle_cloud(&[point], 0).fields)
        } else if topic == GAS.name {
            let f = [0.5f32];
            field_names(
                &gas_grid(
                    (1, 1.0, 1.0),
                    0.01,
                    &[("porosity", &f), ("gas_speed_m_s", &f), ("pressure_pa", &f)],
                    0,
                )
                .fields,
            )
        } else if topic == COLLISION_GRID.name {
            field_names(&collision_grid(&window, 0).fields)
        } else {
            panic!("{topic}: not a point cloud or grid channel")
        }
    };

    for (id, panel) in config {
        if id.starts_with("3D!") {
            for (topic, settings) in panel["topics"].as_object().unwrap() {
                schema_of(topic);
                if let Some(f) = settings.get("colorField").and_then(Value::as_str) {
                    assert!(
                        colourable(topic).iter().any(|n| n == f),
                        "{id}: {topic} has no field {f}"
                    );
                }
            }
        } else if id.starts_with("Plot!") {
            for p in panel["paths"].as_array().unwrap() {
                let value = p["value"].as_str().unwrap();
                let dot = value
                    .find('.')
                    .unwrap_or_else(|| panic!("{id}: {value} has no field"));
                let (topic, path) = (&value[..dot], &value[dot + 1..]);
                assert!(
                    has_path(&schema_of(topic), path),
                    "{id}: {topic} has no {path}"
                );
            }
        } else if id.starts_with("RawMessages!") {
            schema_of(panel["topicPath"].as_str().unwrap());
        } else if id.starts_with("RosOut!") {
            // the Log panel's config: search terms, level, its topic
            assert!(panel["searchTerms"].is_array() && panel["minLogLevel"].is_u64());
            let topic = panel["topicToRender"].as_str().unwrap();
            let channel = CHANNELS.iter().find(|c| c.topic == topic);
            assert_eq!(
                channel.map(|c| c.schema_name),
                Some("foxglove.Log"),
                "{id}: {topic}"
            );
        }
    }
}
