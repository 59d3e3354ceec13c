//! Driving episodes: the one layer that runs the agent against an environment and its
//! oracles — live, recorded into a trace, replayed from one, or filled.
//!
//! Roles, and how they call each other:
//! - [`drive::drive()`] runs one episode: it steps the [`crate::core::Agent`] against any
//!   [`crate::oracle::env::Env`] and an [`crate::oracle::Oracles`] bundle, behind the
//!   episode's memo layer, until the agent stops or the step limit.
//! - [`oracle_set::OracleSet`] builds the oracles a [`RunConfig`] names (simulated, HTTP,
//!   ONNX); [`builtin_world`] is the one constructor that names the builtin world, [`builtin`] the conveniences over it.
//! - [`record::record_episode`] wraps the env in a [`record::RecordingEnv`] and the
//!   oracles in the [`record::Recorder`] layer, then drives; with an old trace, a
//!   [`answers::ReplayLayer`] in fill mode sits inside the recorder.
//! - [`replay::replay_trace`] drives against a [`replay::ReplayEnv`] and the replay layer,
//!   checking every step's hash link against the trace.
//! - [`set::run_set`] runs an episode set in parallel (any [`set::World`]) under the
//!   [`sched`] scheduler — up to `--vlm-concurrency` episodes in progress, at most
//!   `--threads` of them computing, a live oracle's wait holding no CPU slot — journaling
//!   each finished episode ([`journal`]) so an interrupted run resumes; [`queue`] shares a
//!   list of jobs, largest first, among worker threads (replaying a folder).
//! - [`replay::review_trace`] checks a trace against today's configuration
//!   ([`replay::today`]) and continues a diverged episode.
//!
//! - [`map_pool`] keeps finished agents' maps, cleared, for the next episode's agent.
//!
//! Results are collected in episode (or file) order, so nothing here depends on the
//! thread count. Per-episode seeds come from the run seed and the episode id
//! ([`oracle_set::component_seed`]), never from execution order.

pub mod answers;
pub mod builtin;
pub mod builtin_world;
pub mod drive;
pub mod env_check;
pub mod error;
pub mod exec;
pub mod journal;
pub mod map_pool;
pub mod oracle_set;
pub mod prompts;
pub mod queue;
pub mod record;
pub mod replay;
pub mod sched;
pub mod set;

pub use drive::{drive, Artifacts};
pub use error::RunError;

use crate::eval::config::{RunConfig, RunOptions};
use crate::eval::episodes::EpisodeSpec;
use crate::eval::results::EpisodeResult;
use crate::trace::schema::RunMeta;
use crate::trace::TraceError;
use std::path::Path;

/// What histnav's traces say about their run: the episode, the run configuration and the
/// episode's result (the trace format is generic over it).
#[derive(Debug, Clone, PartialEq)]
pub enum Meta {}

impl RunMeta for Meta {
    type Episode = EpisodeSpec;
    type Config = RunConfig;
    type Result = EpisodeResult;
    type Options = RunOptions;
    fn episode_id(e: &EpisodeSpec) -> &str {
        &e.id
    }
    fn episode_id_problem(e: &EpisodeSpec) -> Option<String> {
        crate::eval::episodes::id_problem(&e.id)
    }
    fn episode_target(e: &EpisodeSpec) -> String {
        e.target.to_string()
    }
    fn policy(c: &RunConfig) -> String {
        c.agent.policy.to_string()
    }
    fn camera_size(c: &RunConfig) -> (u32, u32) {
        (c.camera.width, c.camera.height)
    }
}

/// A histnav trace as read.
/// What every episode of a run shares: its configuration, the explicit options it was
/// built from (recorded in each trace, so a replay rebuilds it over today's defaults; None
/// for a configuration built in code, which replays as recorded) and the prompt templates.
#[derive(Clone, Copy)]
pub struct RunContext<'a> {
    pub cfg: &'a RunConfig,
    pub options: Option<&'a RunOptions>,
    pub prompts: &'a std::sync::Arc<crate::core::prompt::Prompts>,
}

impl<'a> RunContext<'a> {
    /// A configuration built in code (no options recorded).
    pub fn new(cfg: &'a RunConfig, prompts: &'a std::sync::Arc<crate::core::prompt::Prompts>) -> Self {
        RunContext { cfg, options: None, prompts }
    }
}

pub type Trace = crate::trace::reader::Trace<Meta>;
pub type Header = crate::trace::schema::Header<Meta>;
pub type Footer = crate::trace::schema::Footer<Meta>;

/// Reads a trace as a replay needs it.
pub fn read_trace(path: &Path) -> Result<Trace, TraceError> {
    crate::trace::reader::read_trace::<Meta>(path)
}

/// Reads a trace hashing every blob, frames included (`histnav inspect`).
pub fn read_trace_verified(path: &Path) -> Result<Trace, TraceError> {
    crate::trace::reader::read_trace_verified::<Meta>(path)
}

/// Reads a trace as `options` say.
pub fn read_trace_with(path: &Path, options: crate::trace::reader::ReadOptions) -> Result<Trace, TraceError> {
    crate::trace::reader::read_trace_with::<Meta>(path, options)
}
