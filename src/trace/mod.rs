//! MCAP traces: content-addressed recording, bit-exact replay, divergence reports.
//!
//! One MCAP file per episode (see `docs/trace-format.md` for the channels and schemas).
//! This layer owns the format only: [`writer`] writes a trace, [`reader`] reads one back
//! (tier by tier), [`inspect`] reports on and diffs traces. Recording and replay are
//! layers of the run ([`crate::run::record`], [`crate::run::replay`]); requests are matched
//! by their key ([`crate::oracle::key`]): the sha256 of the canonical encoding of
//! everything that determines an answer. A request the trace does not hold, an action the
//! trace did not execute, or a per-step state hash that differs stops the episode with a
//! [`Divergence`].
//!
//! Record modes, as users of VCR-style recorders expect:
//! - `record` (`run --record DIR`): call live, write everything;
//! - `replay` (`replay`, the default): never call live; a miss is a divergence;
//! - `fill` (`replay --mode fill --out DIR`): serve what the trace holds, call the live
//!   oracle only for misses, and write a new trace with both.

pub mod chunks;
pub mod inspect;
pub mod reader;
pub mod schema;
pub mod writer;

/// The trace format's version (header field `format_version`).
/// Version 2 put sensor frames on their own topics ([`TOPIC_FRAME_RGB`], …), in chunks
/// of their own; version 1 traces (frames on [`TOPIC_BLOB`]) still read and replay.
pub const FORMAT_VERSION: u32 = 2;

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

pub use crate::oracle::divergence::{Divergence, FieldDiff};
pub use crate::oracle::key::KEY_SCHEMA;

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
