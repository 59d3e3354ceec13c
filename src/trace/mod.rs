//! MCAP traces: content-addressed recording, bit-exact replay, divergence reports.
//!
//! One MCAP file per episode (see `docs/trace-format.md` for the channels and schemas).
//! Recording wraps live implementations of the oracle traits ([`record`]); replay
//! implements the same traits by looking answers up in a trace ([`replay`]). Requests are
//! matched by their key ([`key`]): the sha256 of the canonical encoding of everything that
//! determines an answer. A request the trace does not hold, an action the trace did not
//! execute, or a per-step state hash that differs stops the episode with a [`Divergence`].
//!
//! Record modes, as users of VCR-style recorders expect:
//! - `record` (`run --record DIR`): call live, write everything;
//! - `replay` (`replay`, the default): never call live; a miss is a divergence;
//! - `fill` (`replay --mode fill --out DIR`): serve what the trace holds, call the live
//!   oracle only for misses, and write a new trace with both.

pub mod chunks;
pub mod inspect;
pub mod key;
pub mod reader;
pub mod record;
pub mod replay;
pub mod schema;
pub mod writer;

use serde::{Deserialize, Serialize};

/// The trace format's version (header field `format_version`).
/// Version 2 put sensor frames on their own topics ([`TOPIC_FRAME_RGB`], …), in chunks
/// of their own; version 1 traces (frames on [`TOPIC_BLOB`]) still read and replay.
pub const FORMAT_VERSION: u32 = 2;
/// The request-key derivation's version (part of every key).
pub const KEY_SCHEMA: u32 = 1;

pub const TOPIC_HEADER: &str = "/histnav/header";
pub const TOPIC_OBSERVATION: &str = "/histnav/env/observation";
pub const TOPIC_ACTION: &str = "/histnav/env/action";
pub const TOPIC_ORACLE: &str = "/histnav/oracle";
pub const TOPIC_STEP: &str = "/histnav/agent/step";
pub const TOPIC_BLOB: &str = "/histnav/blob";
/// Sensor frames (schema [`schema::SCHEMA_BLOB`], like every blob), one topic per kind;
/// a chunk holding frames holds nothing else (see `docs/trace-format.md`).
pub const TOPIC_FRAME_RGB: &str = "/histnav/frame/rgb";
pub const TOPIC_FRAME_DEPTH: &str = "/histnav/frame/depth";
pub const TOPIC_FRAME_SEMANTIC: &str = "/histnav/frame/semantic";
pub const TOPIC_FOOTER: &str = "/histnav/footer";

/// Where replay stopped following the trace, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Divergence {
    pub episode: String,
    pub step: u32,
    /// `vlm`, `detector`, `segmenter` (a request the trace lacks), `action` (the agent
    /// chose another action), `state_hash` (same answers, different decision or state),
    /// `length` (the trace ends or goes on).
    pub kind: String,
    pub recorded: serde_json::Value,
    pub now: serde_json::Value,
    /// Field-by-field differences between the closest recorded request (or step) and now.
    pub differing_fields: Vec<FieldDiff>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FieldDiff {
    pub field: String,
    pub recorded: serde_json::Value,
    pub now: serde_json::Value,
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "divergence in episode {} at step {} ({}):", self.episode, self.step, self.kind)?;
        if self.differing_fields.is_empty() {
            writeln!(f, "  recorded: {}", short(&self.recorded))?;
            writeln!(f, "  now:      {}", short(&self.now))?;
        }
        for d in &self.differing_fields {
            writeln!(f, "  field `{}` differs:", d.field)?;
            writeln!(f, "    recorded: {}", short(&d.recorded))?;
            writeln!(f, "    now:      {}", short(&d.now))?;
        }
        Ok(())
    }
}

fn short(v: &serde_json::Value) -> String {
    let s = v.to_string();
    if s.chars().count() > 300 {
        format!("{}… ({} chars)", s.chars().take(300).collect::<String>(), s.len())
    } else {
        s
    }
}

#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path}: not a readable MCAP trace: {message}")]
    Unreadable { path: String, message: String },
    #[error("{path}: {message}")]
    Invalid { path: String, message: String },
    #[error("{path}: trace format version {found} is newer than this histnav reads ({supported}); upgrade histnav")]
    TooNew { path: String, found: u32, supported: u32 },
    #[error("cannot write trace {path}: {message}")]
    Write { path: String, message: String },
}
