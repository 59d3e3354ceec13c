//! The messages of a trace, each encoded as msgpack (rmp-serde, struct-as-map) on its own
//! channel, with a schema name carrying the version.
//!
//! The format owns the framing; what a header says about the run (the episode, the
//! configuration) and what a footer says about its result are the run layer's types,
//! named through [`RunMeta`], so the format does not depend on the layers that drive
//! episodes.

use crate::core::prompt::Prompts;
use crate::math::Pose2;
use crate::oracle::env::EpisodeMeasures;
use crate::oracle::OracleKind;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Debug;

/// The run description a trace carries: its episode, configuration and result types, and
/// the few facts the format itself reads from them.
pub trait RunMeta: Clone + Debug + PartialEq + Send + Sync + 'static {
    type Episode: Serialize + DeserializeOwned + Clone + Debug + PartialEq + Send + Sync;
    type Config: Serialize + DeserializeOwned + Clone + Debug + PartialEq + Send + Sync;
    type Result: Serialize + DeserializeOwned + Clone + Debug + PartialEq + Send + Sync;
    /// The options the run was given explicitly (what rebuilds its configuration).
    type Options: Serialize + DeserializeOwned + Clone + Debug + PartialEq + Send + Sync;
    fn episode_id(e: &Self::Episode) -> &str;
    /// Why the episode's id cannot name a file, if it cannot (a header with such an id is
    /// corrupt: ids become file names).
    fn episode_id_problem(e: &Self::Episode) -> Option<String>;
    /// The episode's target, in words.
    fn episode_target(e: &Self::Episode) -> String;
    /// The policy the configuration runs, in words.
    fn policy(c: &Self::Config) -> String;
    /// The camera's width and height in pixels (frames are checked against it).
    fn camera_size(c: &Self::Config) -> (u32, u32);
}

pub const SCHEMA_HEADER: &str = "histnav.EpisodeHeader/1";
pub const SCHEMA_OBSERVATION: &str = "histnav.Observation/1";
pub const SCHEMA_ACTION: &str = "histnav.EnvAction/1";
pub const SCHEMA_ORACLE: &str = "histnav.OracleExchange/1";
pub const SCHEMA_STEP: &str = "histnav.AgentStep/1";
pub const SCHEMA_BLOB: &str = "histnav.Blob/1";
pub const SCHEMA_FOOTER: &str = "histnav.EpisodeFooter/1";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(bound = "")]
pub struct Header<M: RunMeta> {
    pub format: String,
    pub format_version: u32,
    pub key_schema: u32,
    pub histnav_version: String,
    pub git_revision: String,
    pub episode: M::Episode,
    pub config: M::Config,
    pub prompts: Prompts,
    /// Seeds of every seeded component, by name.
    pub seeds: BTreeMap<String, u64>,
    /// The options the run was given explicitly (absent in traces recorded before they
    /// were kept).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub options: Option<M::Options>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObservationMsg {
    pub step: u32,
    pub odometry: Pose2,
    pub width: u32,
    pub height: u32,
    /// Blob ids (sha256 of the stored bytes): RGB u8, depth f32 LE, semantics u32 LE.
    pub rgb: String,
    pub depth: String,
    pub semantic: Option<String>,
    /// The RGB frame's image hash as request keys use it ([`crate::oracle::frame::image_sha256`],
    /// hex), recorded so a replay need not hash every frame again (format 2; absent in 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image_sha256: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionMsg {
    pub step: u32,
    pub action: crate::task::Action,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OracleMsg {
    pub step: u32,
    pub oracle: OracleKind,
    /// The request key (hex sha256 of the canonical request fields).
    pub key: String,
    /// The canonical request fields (what the key hashes).
    pub request: serde_json::Value,
    /// Blob id of the response payload; None when the call failed.
    pub response: Option<String>,
    pub error: Option<String>,
    /// Wall-clock latency of the live call, microseconds. Timing only: never hashed,
    /// never part of a key; 0 for a replayed answer.
    pub latency_us: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlobMsg {
    pub sha256: String,
    pub kind: String,
    /// msgpack `bin`, not an array of integers.
    #[serde(with = "serde_bytes")]
    pub bytes: Vec<u8>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(bound = "")]
pub struct Footer<M: RunMeta> {
    pub complete: bool,
    pub steps: u32,
    pub final_hash: String,
    pub result: Option<M::Result>,
    pub measures: Option<EpisodeMeasures>,
    pub error: Option<String>,
    /// The env's own top-down map of the episode, when it sent one (pictures only;
    /// absent in traces of the builtin world and of envs that send none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub top_down: Option<crate::oracle::env::TopDown>,
}
