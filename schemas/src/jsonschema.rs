//! JSON schemas for MCAP channels, in the subset Foxglove decodes: an object
//! root, every subschema inline (no `$ref`), one type per field (no nullable
//! unions), and bytes as base64 strings marked `"contentEncoding": "base64"`.

use schemars::{JsonSchema, generate::SchemaSettings};
use serde_json::Value;

/// The schema of `M`, with every subschema inlined.
pub fn schema_for<M: JsonSchema>() -> Value {
    let mut v = SchemaSettings::draft07()
        .with(|s| s.inline_subschemas = true)
        .into_generator()
        .into_root_schema_for::<M>()
        .to_value();
    flatten_string_enums(&mut v);
    v
}

/// schemars writes a unit enum whose variants have doc comments as a `oneOf`
/// of `const` strings; Foxglove wants the plain `{"type": "string", "enum"}`.
fn flatten_string_enums(v: &mut Value) {
    match v {
        Value::Object(map) => {
            let consts: Option<Vec<Vec<Value>>> =
                map.get("oneOf").and_then(Value::as_array).and_then(|alts| {
                    alts.iter()
                        .map(|a| match (a.get("const"), a.get("enum")) {
                            (Some(c), _) if c.is_string() => Some(vec![c.clone()]),
                            (_, Some(Value::Array(e))) if e.iter().all(Value::is_string) => {
                                Some(e.clone())
                            }
                            _ => None,
                        })
                        .collect()
                });
            let consts: Option<Vec<Value>> = consts.map(|c| c.into_iter().flatten().collect());
            if let Some(consts) = consts {
                map.remove("oneOf");
                map.insert("type".into(), Value::from("string"));
                map.insert("enum".into(), Value::Array(consts));
            }
            map.values_mut().for_each(flatten_string_enums);
        }
        Value::Array(items) => items.iter_mut().for_each(flatten_string_enums),
        _ => {}
    }
}

/// Checks that `schema` stays in Foxglove's JSON-schema subset; returns every
/// violation found, each with its JSON pointer.
pub fn foxglove_violations(schema: &Value) -> Vec<String> {
    let mut found = Vec::new();
    if schema.get("type").and_then(Value::as_str) != Some("object") {
        found.push("/: the root must be `\"type\": \"object\"`".to_owned());
    }
    walk(schema, "", &mut found);
    found
}

fn walk(v: &Value, at: &str, found: &mut Vec<String>) {
    match v {
        Value::Object(map) => {
            for (k, child) in map {
                let here = format!("{at}/{k}");
                match k.as_str() {
                    "$ref" | "$defs" | "definitions" => {
                        found.push(format!("{here}: subschemas must be inline"))
                    }
                    "type" if !child.is_string() => {
                        found.push(format!("{here}: one type per field, got {child}"))
                    }
                    "anyOf" | "oneOf" | "allOf" => {
                        found.push(format!("{here}: unions are not decoded"))
                    }
                    "contentEncoding" if child != "base64" => {
                        found.push(format!("{here}: bytes must be base64"))
                    }
                    _ => {}
                }
                if k == "properties"
                    && let Value::Object(props) = child
                {
                    // keys here are field names (a field may be called "type"), values schemas
                    for (name, schema) in props {
                        walk(schema, &format!("{here}/{name}"), found);
                    }
                } else {
                    walk(child, &here, found);
                }
            }
        }
        Value::Array(items) => {
            for (i, child) in items.iter().enumerate() {
                walk(child, &format!("{at}/{i}"), found);
            }
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::topics::CHANNELS;

    #[test]
    fn every_channel_schema_is_in_the_foxglove_subset() {
        for c in &CHANNELS {
            let schema = (c.json_schema)();
            let bad = foxglove_violations(&schema);
            assert!(bad.is_empty(), "{}: {bad:?}", c.topic);
        }
    }

    #[test]
    fn the_checker_rejects_refs_and_nullable_unions() {
        #[derive(JsonSchema)]
        #[allow(dead_code)]
        struct Nullable {
            x: Option<f64>,
        }
        let bad = foxglove_violations(&schema_for::<Nullable>());
        assert!(
            bad.iter().any(|m| m.contains("one type per field")),
            "{bad:?}"
        );
        let with_ref = serde_json::json!({"type": "object", "properties": {"a": {"$ref": "#/x"}}});
        assert_eq!(foxglove_violations(&with_ref).len(), 1);
        assert_eq!(
            foxglove_violations(&serde_json::json!({"type": "array"})).len(),
            1
        );
    }
}
