//! Recording: a [`Layer`] that writes every oracle exchange into the episode's trace, an
//! [`Env`] wrapper that writes every observation and action, and the driver that records
//! one episode through any environment.
//!
//! Latency is measured here, at the edge (never in the agent core), and stored beside the
//! hashed data; simulated oracles record 0, so their recordings are byte-identical. A
//! write failure does not interrupt the episode's decisions; it is kept and reported when
//! the episode ends, and the trace then has no `complete` footer.

use crate::core::agent::Agent;
use crate::core::prompt::Prompts;
use crate::eval::config::{RunConfig, RunOptions};
use crate::eval::episodes::EpisodeSpec;
use crate::eval::results::EpisodeResult;
use crate::math::Pose2;
use crate::oracle::env::{CameraSpec, Env, EnvError, EpisodeMeasures, Observation};
use crate::oracle::key::KEY_SCHEMA;
use crate::oracle::layer::{Exchange, Layer, LayeredOracles, Request};
use crate::oracle::{OracleKind, Oracles};
use crate::run::answers::{Answers, ReplayLayer};
use crate::run::drive::drive;
use crate::run::oracle_set::component_seed;
use crate::run::RunContext;
use crate::run::{Footer, Header, RunError, Trace};
use crate::task::Action;
use crate::trace::schema::OracleMsg;
use crate::trace::writer::TraceWriter;
use crate::trace::{TraceError, FORMAT_VERSION};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// The shared recording state of one episode; as a [`Layer`], it records every exchange.
pub struct Recorder {
    writer: Mutex<TraceWriter>,
    /// The step the environment is at (set by [`RecordingEnv`]).
    step: AtomicU32,
    error: Mutex<Option<TraceError>>,
}

impl Recorder {
    pub fn new(writer: TraceWriter) -> Self {
        Recorder { writer: Mutex::new(writer), step: AtomicU32::new(0), error: Mutex::new(None) }
    }

    pub fn step(&self) -> u32 {
        self.step.load(Ordering::Relaxed)
    }

    pub fn set_step(&self, s: u32) {
        self.step.store(s, Ordering::Relaxed)
    }

    /// Runs a write; the first failure is kept for the end of the episode.
    pub fn write(&self, f: impl FnOnce(&mut TraceWriter) -> Result<(), TraceError>) {
        let mut err = self.error.lock().unwrap_or_else(|p| p.into_inner());
        if err.is_some() {
            return;
        }
        let mut w = self.writer.lock().unwrap_or_else(|p| p.into_inner());
        if let Err(e) = f(&mut w) {
            *err = Some(e);
        }
    }

    /// Writes one exchange: the answer's blob, or the failure's text as the trace keeps it.
    fn exchange<E: std::fmt::Display>(&self, oracle: OracleKind, req: &Request, response: Result<(&str, Vec<u8>), &E>, latency_us: u64) {
        let step = self.step();
        self.write(|w| {
            let (resp, error) = match response {
                Ok((kind, bytes)) => (Some(w.blob(step, kind, bytes)?), None),
                Err(e) => (None, Some(e.to_string())),
            };
            w.oracle(&OracleMsg { step, oracle, key: req.key.clone(), request: req.fields.clone(), response: resp, error, latency_us })
        });
    }

    pub fn into_writer(self) -> (TraceWriter, Option<TraceError>) {
        (self.writer.into_inner().unwrap_or_else(|p| p.into_inner()), self.error.into_inner().unwrap_or_else(|p| p.into_inner()))
    }
}

impl Layer for Recorder {
    fn around<X: Exchange>(&self, req: &Request, call: impl FnOnce() -> Result<X::Answer, X::Error>) -> Result<X::Answer, X::Error> {
        #[allow(
            clippy::disallowed_methods,
            reason = "a live call's latency, kept beside its answer and never hashed or compared (0 for simulated oracles)"
        )]
        let t = Instant::now();
        let r = call();
        let us = if req.simulated { 0 } else { t.elapsed().as_micros() as u64 };
        let resp = r.as_ref().map(X::encode);
        self.exchange(X::KIND, req, resp, us);
        r
    }
}

/// An environment whose observations and actions go into the trace.
pub struct RecordingEnv<'r, E: Env> {
    pub inner: E,
    pub rec: &'r Recorder,
}

impl<E: Env> Env for RecordingEnv<'_, E> {
    fn camera(&self) -> CameraSpec {
        self.inner.camera()
    }
    fn reset(&mut self) -> Result<Observation, EnvError> {
        let obs = self.inner.reset()?;
        self.rec.set_step(obs.step);
        self.rec.write(|w| w.observation(&obs));
        Ok(obs)
    }
    fn step(&mut self, action: Action) -> Result<Observation, EnvError> {
        let step = self.rec.step();
        self.rec.write(|w| w.action(step, action));
        let obs = self.inner.step(action)?;
        self.rec.set_step(obs.step);
        self.rec.write(|w| w.observation(&obs));
        Ok(obs)
    }
    fn measures(&self) -> EpisodeMeasures {
        self.inner.measures()
    }
    fn true_pose(&self) -> Pose2 {
        self.inner.true_pose()
    }
    fn done(&self) -> bool {
        self.inner.done()
    }
    fn top_down(&self) -> Option<std::sync::Arc<crate::oracle::env::TopDown>> {
        self.inner.top_down()
    }
    fn env_metrics(&self) -> BTreeMap<String, f64> {
        self.inner.env_metrics()
    }
}

/// Seeds of the simulated components of an episode, for the header.
fn seeds(cfg: &RunConfig, spec: &EpisodeSpec) -> BTreeMap<String, u64> {
    let mut s = BTreeMap::new();
    s.insert("run".into(), cfg.seed);
    s.insert("scene".into(), spec.scene_seed);
    for c in [OracleKind::Vlm, OracleKind::Detector, OracleKind::Segmenter] {
        s.insert(c.as_str().into(), component_seed(cfg, &spec.id, c.as_str()));
    }
    s
}

pub fn header(cfg: &RunConfig, options: Option<&RunOptions>, prompts: &Prompts, spec: &EpisodeSpec) -> Header {
    Header {
        format: "histnav-trace".into(),
        format_version: FORMAT_VERSION,
        key_schema: KEY_SCHEMA,
        histnav_version: env!("CARGO_PKG_VERSION").into(),
        git_revision: option_env!("HISTNAV_GIT_REVISION").unwrap_or("unknown").into(),
        episode: spec.clone(),
        config: cfg.clone(),
        prompts: prompts.clone(),
        seeds: seeds(cfg, spec),
        options: options.cloned(),
    }
}

/// What recording one episode gave.
pub struct Recorded {
    pub result: EpisodeResult,
    pub agent: Agent,
    /// The start, the true pose before every step, and the last pose.
    pub true_path: Vec<Pose2>,
    /// The last step's record (for pictures: the chosen frontier, the waypoint).
    pub last: Option<crate::core::agent::StepRecord>,
    /// Fill mode: the requests the old trace did not hold, which went to the oracles.
    pub misses: crate::run::answers::Misses,
    /// The env's top-down map of the episode, when it sent one.
    pub top_down: Option<Arc<crate::oracle::env::TopDown>>,
}

/// Records one episode of the run `ctx` through `env` and `oracles` into `path`, its
/// header naming the run's explicit options. With `old`, this is fill mode: answers the
/// old trace holds are served from it, only misses call `oracles`; the new trace holds both.
pub fn record_episode<E: Env>(
    ctx: RunContext<'_>,
    spec: &EpisodeSpec,
    env: E,
    oracles: Oracles<'_>,
    path: &Path,
    old: Option<&Trace>,
) -> Result<Recorded, RunError> {
    let RunContext { cfg, options, prompts } = ctx;
    let writer = TraceWriter::create(path, &header(cfg, options, prompts, spec))?;
    let rec = Recorder::new(writer);
    // As run_episode's: the reset pose first, in the env's own frame.
    let mut true_path = Vec::new();
    let mut last = None;
    let (r, measures, misses, top_down) = {
        let mut env = RecordingEnv { inner: env, rec: &rec };
        // Fill mode serves recorded answers first (inside the recorder, so what the old
        // trace answered is recorded again); plain recording calls the oracles directly.
        let step = AtomicU32::new(0);
        let fill = old.map(|t| ReplayLayer::fill(Answers::new(t, &step)));
        let mut oracles = oracles;
        let mut filled = None;
        let inner = match &fill {
            Some(layer) => filled.insert(LayeredOracles::new(layer, oracles)).oracles(),
            None => oracles.reborrow(),
        };
        let mut recorded = LayeredOracles::new(&rec, inner);
        let r = drive(cfg, prompts, spec, &mut env, recorded.oracles(), |s, p| {
            true_path.push(p);
            rec.write(|w| w.step_record(s));
            last = Some(s.clone());
            Ok(())
        });
        let measures = env.measures();
        true_path.push(env.true_pose());
        (r, measures, fill.as_ref().map(|f| f.misses()).unwrap_or_default(), env.top_down())
    };
    let (writer, write_error) = rec.into_writer();
    let footer = match &r {
        Ok((result, agent)) => Footer {
            complete: write_error.is_none(),
            steps: result.steps,
            final_hash: agent.hash_hex(),
            result: Some(result.clone()),
            measures: Some(measures),
            error: write_error.as_ref().map(|e| e.to_string()),
            top_down: top_down.as_deref().cloned(),
        },
        Err(e) => Footer {
            complete: false,
            steps: measures.steps,
            final_hash: String::new(),
            result: None,
            measures: None,
            error: Some(e.to_string()),
            top_down: top_down.as_deref().cloned(),
        },
    };
    writer.finish(&footer)?;
    if let Some(e) = write_error {
        return Err(e.into());
    }
    let (result, agent) = r?;
    Ok(Recorded { result, agent, true_path, last, misses, top_down })
}
