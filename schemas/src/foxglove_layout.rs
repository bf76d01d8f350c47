//! The Foxglove layout of a run: `docs/foxglove/layout.json` (built into
//! the binaries) with the bed panel's camera fitted to the run's own bed,
//! written beside the recording as `DIR/foxglove-layout.json` by `coupler
//! live`. The committed layout frames the study's pseudo-3D bed (0.10 ×
//! 0.01 × 0.30 m); the mini beds (3 × 9 cm) are small in it and the 3D bed
//! (0.60 m tall) runs off its top.

use serde_json::Value;

/// The committed layout, as the binaries carry it.
pub const LAYOUT_JSON: &str = include_str!("../../docs/foxglove/layout.json");

/// The bed panel's id in the layout.
pub const BED_PANEL: &str = "3D!bed";

/// Room around the bed in the view: its larger side takes this share of
/// the view's height.
const FILL: f64 = 0.9;

/// The layout with the bed panel centred on a bed of `size_m` (width x,
/// depth y, height z, m) and at the distance where the bed's height and
/// width fill [`FILL`] of the view (the camera looks along +y on the
/// horizon, its vertical field `fovy`; a view at least as wide as tall is
/// assumed, as Foxglove's panels are). Everything else is the committed
/// layout's. `None` where the layout has no such camera (a layout file
/// edited by hand).
pub fn fitted_to_bed(size_m: [f64; 3]) -> Option<Value> {
    let mut layout: Value = serde_json::from_str(LAYOUT_JSON).ok()?;
    let camera = layout
        .get_mut("configById")?
        .get_mut(BED_PANEL)?
        .get_mut("cameraState")?;
    let fovy = camera.get("fovy")?.as_f64()?;
    let [w, d, h] = size_m;
    let extent = h.max(w);
    camera["targetOffset"] = serde_json::json!([w / 2.0, d / 2.0, h / 2.0]);
    camera["distance"] = serde_json::json!(extent / FILL / (2.0 * (fovy.to_radians() / 2.0).tan()));
    camera["far"] = serde_json::json!((10.0 * extent).max(10.0));
    Some(layout)
}

/// The panels that show a bed: its particles and gas, its pressure drop
/// and its mean height. A well-mixed scene has none of them.
pub const BED_PANELS: [&str; 3] = [BED_PANEL, "Plot!pressure", "Plot!height"];

/// The layout for a scene without a bed (well mixed): the committed one
/// without [`BED_PANELS`], each split that held one replaced by its other
/// side, so the remaining panels take the room. `None` where the layout
/// is not the committed one's shape (a layout file edited by hand).
pub fn without_bed() -> Option<Value> {
    let mut layout: Value = serde_json::from_str(LAYOUT_JSON).ok()?;
    let tree = without(layout.get("layout")?, &BED_PANELS)?;
    layout["layout"] = tree;
    let config = layout.get_mut("configById")?.as_object_mut()?;
    for id in BED_PANELS {
        config.remove(id);
    }
    Some(layout)
}

/// The panel ids a layout tree places, in tree order (a panel id, or a
/// split with `first` and `second`; anything else places nothing).
pub fn placed(node: &Value) -> Vec<String> {
    match node {
        Value::String(id) => vec![id.clone()],
        Value::Object(split) => [split.get("first"), split.get("second")]
            .into_iter()
            .flatten()
            .flat_map(placed)
            .collect(),
        _ => Vec::new(),
    }
}

/// A layout tree (a panel id, or a split with `first` and `second`)
/// without the panels `drop`; `None` if none of it is left.
fn without(node: &Value, drop: &[&str]) -> Option<Value> {
    match node {
        Value::String(id) => (!drop.contains(&id.as_str())).then(|| node.clone()),
        Value::Object(split) => {
            let first = without(split.get("first")?, drop);
            let second = without(split.get("second")?, drop);
            match (first, second) {
                (Some(a), Some(b)) => {
                    let mut kept = node.clone();
                    kept["first"] = a;
                    kept["second"] = b;
                    Some(kept)
                }
                (Some(one), None) | (None, Some(one)) => Some(one),
                (None, None) => None,
            }
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Without the bed, the layout places exactly the configured panels,
    /// none of them a bed's, every other panel of the committed layout
    /// kept as it was.
    #[test]
    fn a_layout_without_a_bed_keeps_every_other_panel() {
        let committed: Value = serde_json::from_str(LAYOUT_JSON).unwrap();
        let wm = without_bed().unwrap();
        let mut ids = placed(&wm["layout"]);
        let mut configured: Vec<String> = wm["configById"]
            .as_object()
            .unwrap()
            .keys()
            .cloned()
            .collect();
        ids.sort();
        configured.sort();
        assert_eq!(ids, configured);
        let mut want: Vec<String> = committed["configById"]
            .as_object()
            .unwrap()
            .keys()
            .filter(|k| !BED_PANELS.contains(&k.as_str()))
            .cloned()
            .collect();
        want.sort();
        assert_eq!(ids, want);
        assert_eq!(
            ids.len() + BED_PANELS.len(),
            committed["configById"].as_object().unwrap().len()
        );
        for id in &ids {
            assert_eq!(wm["configById"][id], committed["configById"][id], "{id}");
        }
    }

    fn bed_camera(layout: &Value) -> &Value {
        &layout["configById"][BED_PANEL]["cameraState"]
    }

    /// The committed layout frames the study's pseudo-3D bed; fitted to
    /// the 3D bed (0.10 × 0.05 × 0.60 m) and the mini bed (0.03 × 0.01 ×
    /// 0.09 m), the camera is centred on each and the bed's height fills
    /// 90 % of the view; nothing but the bed camera differs.
    #[test]
    fn the_bed_camera_is_fitted_to_the_bed() {
        let committed: Value = serde_json::from_str(LAYOUT_JSON).unwrap();
        for size in [[0.10, 0.05, 0.60], [0.03, 0.01, 0.09], [0.10, 0.01, 0.30]] {
            let fitted = fitted_to_bed(size).unwrap();
            let c = bed_camera(&fitted);
            let offset: Vec<f64> = c["targetOffset"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            assert_eq!(offset, [size[0] / 2.0, size[1] / 2.0, size[2] / 2.0]);
            let (d, fovy) = (c["distance"].as_f64().unwrap(), c["fovy"].as_f64().unwrap());
            let view = 2.0 * d * (fovy.to_radians() / 2.0).tan();
            assert!((size[2] / view - FILL).abs() < 1e-12, "{size:?}: {view}");
            assert!(c["far"].as_f64().unwrap() > d + size[1]);
            let mut rest = fitted.clone();
            rest["configById"][BED_PANEL]["cameraState"] = bed_camera(&committed).clone();
            assert_eq!(rest, committed, "{size:?}: only the bed camera differs");
        }
    }
}
