//! Protocol files: the JSON form of [`proto::Protocol`] (the session settings and phases a
//! queue item runs), read with the proto3 JSON mapping through the descriptor set, so the
//! Rust client, the CLI and Python (`google.protobuf.json_format`) accept exactly the same
//! files. Field names may be snake_case (as in the `.proto`) or lowerCamelCase; enums are
//! their names (`"PHASE_KIND_COLLECT"`); 64-bit integers are numbers or strings. The schema
//! with examples is `examples/protocols/README.md`.
//!
//! A malformed file is refused with one line that names the field (its path, e.g.
//! `phases[2].signals[0].sine.period_s`) and what is wrong with it.

use std::path::Path;
use std::sync::OnceLock;

use prost_reflect::{DescriptorPool, DynamicMessage, MessageDescriptor};

use crate::proto;

/// Full name of the message a protocol file holds.
pub const PROTOCOL_MESSAGE: &str = "pamrc.v1.Protocol";
/// Largest protocol file read, bytes (a 10^6-step explicit sequence is about 20 MB).
pub const MAX_PROTOCOL_FILE_BYTES: u64 = 64 << 20;

/// Why a protocol file was refused.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ProtocolError {
    /// The file could not be read.
    #[error("{file}: {reason}")]
    Read {
        /// The file.
        file: String,
        /// Why.
        reason: String,
    },
    /// The JSON does not fit the schema; `field` is the path of the offending field.
    #[error("{file}: field `{field}`: {reason}")]
    Field {
        /// The file.
        file: String,
        /// The field's path (`phases[1].steps`), or `(top level)`.
        field: String,
        /// What is wrong, with the line and column.
        reason: String,
    },
}

fn descriptor() -> Result<MessageDescriptor, String> {
    static POOL: OnceLock<Result<DescriptorPool, String>> = OnceLock::new();
    let pool = POOL
        .get_or_init(|| DescriptorPool::decode(pamrc_proto::FILE_DESCRIPTOR_SET).map_err(|e| e.to_string()))
        .as_ref()
        .map_err(|e| format!("the built-in descriptors do not decode: {e}"))?;
    pool.get_message_by_name(PROTOCOL_MESSAGE)
        .ok_or_else(|| format!("the built-in descriptors lack {PROTOCOL_MESSAGE}"))
}

/// The dotted path of a serde_path_to_error path (`phases[1].steps`).
fn dotted(path: &serde_path_to_error::Path) -> String {
    let mut out = String::new();
    for seg in path.iter() {
        match seg {
            serde_path_to_error::Segment::Seq { index } => out.push_str(&format!("[{index}]")),
            serde_path_to_error::Segment::Map { key } | serde_path_to_error::Segment::Enum { variant: key } => {
                if !out.is_empty() {
                    out.push('.');
                }
                out.push_str(key);
            }
            // An unknown segment names nothing (serde_path_to_error as locked after the
            // merges, 0.1.20, reports one for a document that ends inside its top-level
            // object): dropped there.
            serde_path_to_error::Segment::Unknown if out.is_empty() => {}
            serde_path_to_error::Segment::Unknown => out.push_str(".?"),
        }
    }
    if out.is_empty() {
        "(top level)".into()
    } else {
        out
    }
}

/// The protocol of JSON `text`; `file` names it in errors.
pub fn from_json(text: &str, file: &str) -> Result<proto::Protocol, ProtocolError> {
    let field = |field: String, reason: String| ProtocolError::Field {
        file: file.to_string(),
        field,
        reason: reason.replace('\n', " "),
    };
    let desc = descriptor().map_err(|r| field("(top level)".into(), r))?;
    let mut json = serde_json::Deserializer::from_str(text);
    let mut track = serde_path_to_error::Track::new();
    let message = DynamicMessage::deserialize(desc, serde_path_to_error::Deserializer::new(&mut json, &mut track))
        .map_err(|e| field(dotted(&track.path()), e.to_string()))?;
    json.end().map_err(|e| field("(top level)".into(), e.to_string()))?;
    let protocol: proto::Protocol = message
        .transcode_to()
        .map_err(|e| field("(top level)".into(), e.to_string()))?;
    check(&protocol).map_err(|(f, r)| field(f, r))?;
    Ok(protocol)
}

/// The protocol of the JSON file `path`.
pub fn from_file(path: &Path) -> Result<proto::Protocol, ProtocolError> {
    let file = path.display().to_string();
    let read = |reason: String| ProtocolError::Read {
        file: file.clone(),
        reason,
    };
    let len = std::fs::metadata(path).map_err(|e| read(e.to_string()))?.len();
    if len > MAX_PROTOCOL_FILE_BYTES {
        return Err(read(format!(
            "{len} bytes is more than a protocol file may have ({MAX_PROTOCOL_FILE_BYTES})"
        )));
    }
    let text = std::fs::read_to_string(path).map_err(|e| read(e.to_string()))?;
    from_json(&text, &file)
}

/// The protocol as pretty JSON (proto3 JSON mapping, snake_case names as in the `.proto`).
pub fn to_json(protocol: &proto::Protocol) -> Result<String, ProtocolError> {
    let err = |reason: String| ProtocolError::Field {
        file: "(protocol)".into(),
        field: "(top level)".into(),
        reason,
    };
    let desc = descriptor().map_err(err)?;
    let mut message = DynamicMessage::new(desc);
    message.transcode_from(protocol).map_err(|e| err(e.to_string()))?;
    let options = prost_reflect::SerializeOptions::new().use_proto_field_name(true);
    let mut out = Vec::new();
    let mut ser = serde_json::Serializer::pretty(&mut out);
    message
        .serialize_with_options(&mut ser, &options)
        .map_err(|e| err(e.to_string()))?;
    String::from_utf8(out).map_err(|e| err(e.to_string()))
}

/// What the schema alone cannot say: a protocol needs phases, and each phase a kind. The
/// server checks the rest against the rigs at submission.
fn check(p: &proto::Protocol) -> Result<(), (String, String)> {
    if p.phases.is_empty() {
        return Err(("phases".into(), "no phases: a protocol needs at least one".into()));
    }
    for (i, ph) in p.phases.iter().enumerate() {
        if ph.kind == proto::PhaseKind::Unspecified as i32 {
            return Err((
                format!("phases[{i}].kind"),
                "missing: one of PHASE_KIND_WASHOUT, PHASE_KIND_COLLECT, PHASE_KIND_TRAIN, PHASE_KIND_OPEN, PHASE_KIND_CLOSED".into(),
            ));
        }
        if ph.kind != proto::PhaseKind::Train as i32 && ph.steps == 0 {
            return Err((
                format!("phases[{i}].steps"),
                "missing or 0: give the phase's steps".into(),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"{
        "label": "tiny",
        "session": { "reset_seed": "7", "tauS": 0.1, "ridge": { "lambda": 1e-4 } },
        "phases": [
            { "kind": "PHASE_KIND_WASHOUT", "steps": 10, "signals": [{ "sine": { "amplitude_mpa": 0.2, "offset_mpa": 0.3, "period_s": 1.2 } }] },
            { "kind": "PHASE_KIND_TRAIN" }
        ]
    }"#;

    #[test]
    fn a_protocol_reads_with_snake_or_camel_case_and_round_trips() {
        let p = from_json(GOOD, "t.json").unwrap();
        let s = p.session.clone().unwrap();
        assert_eq!((s.reset_seed, s.tau_s), (Some(7), 0.1));
        assert_eq!(p.phases.len(), 2);
        assert_eq!(p.phases[0].steps, 10);
        let again = from_json(&to_json(&p).unwrap(), "again.json").unwrap();
        assert_eq!(again, p);
    }

    #[test]
    fn a_malformed_file_gets_one_line_naming_the_field() {
        let cases = [
            (GOOD.replace("\"steps\": 10", "\"steps\": \"ten\""), "phases[0].steps"),
            (GOOD.replace("period_s", "period"), "phases[0].signals[0].sine"),
            (GOOD.replace("PHASE_KIND_TRAIN", "PHASE_KIND_TRIAN"), "phases[1].kind"),
            (GOOD.replace("\"tauS\": 0.1", "\"tauS\": true"), "session.tauS"),
            (r#"{"phases": []}"#.to_string(), "phases"),
            (r#"{"phases": [{"steps": 3}]}"#.to_string(), "phases[0].kind"),
            ("{".to_string(), "(top level)"),
        ];
        for (text, want) in cases {
            let e = from_json(&text, "p.json").unwrap_err().to_string();
            assert!(e.contains(&format!("field `{want}")), "{want}: {e}");
            assert!(!e.contains('\n'), "{e}");
            assert!(e.starts_with("p.json: "), "{e}");
        }
    }
}
