//! Sealed JSON: a document that carries the sha256 of its own content, so an edit, a bit
//! flip or a copy-and-paste between files is found when it is read, never used.
//!
//! The checksum is `sha256` of the document's canonical form — compact JSON with every
//! object's keys in sorted order, the `checksum` field itself left out — so it does not
//! depend on indentation or on the order fields are written in; a value that parses to
//! the same numbers (`0.5` and `0.50`) is the same document. Floats round-trip exactly
//! (serde_json's `float_roundtrip`), so a document read and sealed again has the checksum
//! it was written with.

use serde::Serialize;
use serde_json::{Map, Value};

/// The field that holds the checksum.
pub const FIELD: &str = "checksum";

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SealError {
    #[error("it is not JSON: {0}")]
    NotJson(String),
    #[error("it is not a JSON object")]
    NotAnObject,
    #[error("it carries no checksum (written by a histnav before results were sealed, or edited)")]
    Unsealed,
    #[error("its checksum does not match its content (saved {saved}, calculated {calculated}): the file was edited or damaged")]
    BadChecksum { saved: String, calculated: String },
}

/// `v` with every object's keys in sorted order, whatever map serde_json was built with.
fn sorted(v: &Value) -> Value {
    match v {
        Value::Object(m) => {
            let mut keys: Vec<&String> = m.keys().collect();
            keys.sort();
            Value::Object(keys.into_iter().map(|k| (k.clone(), sorted(&m[k]))).collect::<Map<String, Value>>())
        }
        Value::Array(a) => Value::Array(a.iter().map(sorted).collect()),
        other => other.clone(),
    }
}

/// `body` as a reader of its JSON text will see it: through the text, not
/// `serde_json::to_value`, because an `f32` is written in its shortest form (`0.2`) and read
/// back as the nearest `f64`, not as the `f32`'s exact value.
fn as_read_back<T: Serialize>(body: &T) -> Result<Value, serde_json::Error> {
    serde_json::from_str(&serde_json::to_string(body)?)
}

/// The checksum of an object's content (its `checksum` field left out).
pub fn checksum_of(object: &Map<String, Value>) -> String {
    let mut m = object.clone();
    m.remove(FIELD);
    let text = serde_json::to_string(&sorted(&Value::Object(m))).unwrap_or_default();
    crate::math::sha256_hex(text.as_bytes())
}

/// `body` with its checksum beside it, as it is written: its own fields in their order,
/// then `checksum`.
#[derive(Serialize)]
struct Sealed<'a, T> {
    #[serde(flatten)]
    body: &'a T,
    checksum: String,
}

fn sealed<T: Serialize>(body: &T) -> Result<Sealed<'_, T>, serde_json::Error> {
    let Value::Object(object) = as_read_back(body)? else {
        return Err(serde::ser::Error::custom("only an object can be sealed"));
    };
    Ok(Sealed { body, checksum: checksum_of(&object) })
}

/// `body` as pretty JSON with its checksum as the last field (a trailing newline).
pub fn seal<T: Serialize>(body: &T) -> Result<String, serde_json::Error> {
    Ok(serde_json::to_string_pretty(&sealed(body)?)? + "\n")
}

/// One line of a sealed JSON-lines file: compact JSON, checksum last, no newline.
pub fn seal_line<T: Serialize>(body: &T) -> Result<String, serde_json::Error> {
    serde_json::to_string(&sealed(body)?)
}

/// The content of a sealed document, its checksum checked and removed.
pub fn open(text: &str) -> Result<Value, SealError> {
    let value: Value = serde_json::from_str(text).map_err(|e| SealError::NotJson(e.to_string()))?;
    let Value::Object(mut object) = value else {
        return Err(SealError::NotAnObject);
    };
    let saved = match object.get(FIELD) {
        Some(Value::String(s)) => s.clone(),
        _ => return Err(SealError::Unsealed),
    };
    let calculated = checksum_of(&object);
    if saved != calculated {
        return Err(SealError::BadChecksum { saved, calculated });
    }
    object.remove(FIELD);
    Ok(Value::Object(object))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_sealed_document_opens_to_its_content_whatever_its_layout() {
        let body = json!({"b": [1, 0.1, {"z": true, "a": null}], "a": "x"});
        let text = seal(&body).unwrap();
        assert_eq!(open(&text).unwrap(), body);
        let compact = seal_line(&body).unwrap();
        assert!(!compact.contains('\n'));
        assert_eq!(open(&compact).unwrap(), body, "layout and field order do not count");
        assert_eq!(open(&text.replace("0.1", "0.10")).unwrap(), body, "the same number is the same content");
    }

    #[test]
    fn an_f32_seals_as_it_reads_back() {
        #[derive(Serialize)]
        struct C {
            lambda: f32,
        }
        let text = seal(&C { lambda: 0.2 }).unwrap();
        assert!(text.contains("0.2"), "{text}");
        assert!(open(&text).is_ok(), "{text}");
    }

    #[test]
    fn any_change_of_content_is_refused() {
        let text = seal(&json!({"success": true, "spl": 0.25, "id": "a"})).unwrap();
        for (from, to) in [("true", "false"), ("0.25", "0.26"), ("\"a\"", "\"b\"")] {
            assert!(matches!(open(&text.replacen(from, to, 1)), Err(SealError::BadChecksum { .. })), "{from} → {to}");
        }
        assert_eq!(open("{\"a\": 1}"), Err(SealError::Unsealed));
        assert_eq!(open("[1]"), Err(SealError::NotAnObject));
        assert!(matches!(open("{"), Err(SealError::NotJson(_))));
    }
}
