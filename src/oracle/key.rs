//! Request keys (docs/ARCHITECTURE.md, "Request keys"): the sha256 of the canonical encoding — msgpack with maps
//! in sorted key order — of everything that determines an answer: oracle kind and version,
//! model id, rendered prompt, template hash, sha256 of the raw pixels (of every image of a
//! VLM request, in order), every sampling parameter (defaults made explicit), the
//! key-schema version. Never secrets, endpoints or timestamps.

use crate::oracle::divergence::FieldDiff;
use crate::oracle::frame::Frame;
use crate::oracle::vlm::VlmRequest;
use crate::oracle::OracleKind;
use serde_json::{json, Map, Value};

/// The request-key derivation's version (part of every key).
pub const KEY_SCHEMA: u32 = 1;

/// Oracle versions: bump when an oracle's answers to the same request change meaning.
/// VLM 2: the request carries only what the wire does (no structured task), several
/// images, and the images go before the text.
pub const VLM_ORACLE_VERSION: u32 = 2;
pub const DETECTOR_ORACLE_VERSION: u32 = 1;
pub const SEGMENTER_ORACLE_VERSION: u32 = 1;
pub const POINTNAV_ORACLE_VERSION: u32 = 1;

/// The request's determining fields as a sorted map.
pub fn vlm_fields(req: &VlmRequest) -> Value {
    json!({
        "images_sha256": req.images.iter().map(|f| f.rgb_sha256_hex()).collect::<Vec<_>>(),
        "key_schema": KEY_SCHEMA,
        "max_tokens": req.params.max_tokens,
        "model": req.model,
        "oracle": OracleKind::Vlm,
        "oracle_version": VLM_ORACLE_VERSION,
        "prompt": req.prompt,
        "seed": req.params.seed,
        "temperature": req.params.temperature,
        "template_sha256": req.template_sha256,
        "top_p": req.params.top_p,
    })
}

pub fn detector_fields(model: &str, frame: &Frame) -> Value {
    json!({
        "image_sha256": frame.rgb_sha256_hex(),
        "key_schema": KEY_SCHEMA,
        "model": model,
        "oracle": OracleKind::Detector,
        "oracle_version": DETECTOR_ORACLE_VERSION,
    })
}

pub fn segmenter_fields(model: &str, frame: &Frame, bbox: [f32; 4]) -> Value {
    json!({
        "bbox": bbox,
        "image_sha256": frame.rgb_sha256_hex(),
        "key_schema": KEY_SCHEMA,
        "model": model,
        "oracle": OracleKind::Segmenter,
        "oracle_version": SEGMENTER_ORACLE_VERSION,
    })
}

/// A PointNav policy request: the depth image, the polar goal, the recurrent state (by
/// hash: it is the previous answer's, which the trace holds), the previous action.
pub fn pointnav_fields(model: &str, req: &crate::oracle::pointnav::PointNavRequest<'_>) -> Value {
    json!({
        "depth_sha256": req.frame.depth_sha256_hex(),
        "goal": [req.rho, req.theta],
        "hidden_sha256": crate::oracle::pointnav::hidden_sha256_hex(req.hidden),
        "key_schema": KEY_SCHEMA,
        "model": model,
        "not_done": req.not_done,
        "oracle": OracleKind::PointNav,
        "oracle_version": POINTNAV_ORACLE_VERSION,
        "prev_action": req.prev_action,
    })
}

/// The key of a field map: sha256 of its canonical msgpack (serde_json maps are sorted).
pub fn key_of(fields: &Value) -> String {
    crate::math::sha256_hex(&rmp_serde::to_vec_named(fields).unwrap_or_default())
}

/// Field-by-field differences of two field maps (sorted by field name).
pub fn diff(recorded: &Value, now: &Value) -> Vec<FieldDiff> {
    let empty = Map::new();
    let a = recorded.as_object().unwrap_or(&empty);
    let b = now.as_object().unwrap_or(&empty);
    let mut names: Vec<&String> = a.keys().chain(b.keys()).collect();
    names.sort();
    names.dedup();
    names
        .into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| FieldDiff {
            field: k.clone(),
            recorded: a.get(k).cloned().unwrap_or(Value::Null),
            now: b.get(k).cloned().unwrap_or(Value::Null),
        })
        .collect()
}

/// Leaf-by-leaf differences of two field maps, named by their dotted path under `path`
/// (`config.agent.value_map.lambda`, `vlm.0.scores.go_forward`; arrays of different
/// lengths compared whole).
pub fn leaf_diff(path: &str, a: &Value, b: &Value, out: &mut Vec<FieldDiff>) {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            for k in keys {
                let (va, vb) = (x.get(k).unwrap_or(&Value::Null), y.get(k).unwrap_or(&Value::Null));
                leaf_diff(&format!("{path}.{k}"), va, vb, out);
            }
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => {
            for (k, (va, vb)) in x.iter().zip(y).enumerate() {
                leaf_diff(&format!("{path}.{k}"), va, vb, out);
            }
        }
        _ if a != b => out.push(FieldDiff { field: path.to_string(), recorded: readable(a), now: readable(b) }),
        _ => {}
    }
}

/// A number that is exactly an `f32` written as the `f32` is (`0.2`, not
/// `0.20000000298023224`); anything else as it is.
pub fn readable(v: &Value) -> Value {
    match v.as_f64() {
        Some(x) if v.is_f64() && (x as f32) as f64 == x => {
            format!("{}", x as f32).parse::<f64>().ok().and_then(serde_json::Number::from_f64).map(Value::Number).unwrap_or(v.clone())
        }
        _ => v.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_f32_reads_as_written_and_nested_fields_are_named_by_path() {
        let a = serde_json::json!({"agent": {"value_map": {"lambda": 0.2f32 as f64, "x": 1}}, "y": [1, 2]});
        let b = serde_json::json!({"agent": {"value_map": {"lambda": 0.25f32 as f64, "x": 1}}, "y": [1, 3, 4]});
        let mut d = Vec::new();
        leaf_diff("config", &a, &b, &mut d);
        let shown: Vec<String> = d.iter().map(|f| format!("{}: {} → {}", f.field, f.recorded, f.now)).collect();
        assert_eq!(shown, ["config.agent.value_map.lambda: 0.2 → 0.25", "config.y: [1,2] → [1,3,4]"]);
        let mut d = Vec::new();
        leaf_diff("", &serde_json::json!({"vlm": [{"s": 1}, {"s": 2}]}), &serde_json::json!({"vlm": [{"s": 1}, {"s": 3}]}), &mut d);
        assert_eq!(d.iter().map(|f| f.field.as_str()).collect::<Vec<_>>(), [".vlm.1.s"]);
    }

    #[test]
    fn keys_are_order_independent_and_field_sensitive() {
        let a = json!({"b": 1, "a": "x"});
        let b = json!({"a": "x", "b": 1});
        assert_eq!(key_of(&a), key_of(&b));
        assert_ne!(key_of(&a), key_of(&json!({"a": "x", "b": 2})));
        let d = diff(&a, &json!({"a": "y", "b": 1, "c": true}));
        assert_eq!(d.iter().map(|f| f.field.as_str()).collect::<Vec<_>>(), vec!["a", "c"]);
    }
}
