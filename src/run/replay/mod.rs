//! Replay: the trace's answers as a [`Layer`], the recorded environment ([`ReplayEnv`],
//! in `env`), and the driver
//! that replays one trace verifying every step's state hash (and the fill driver, which
//! records a new trace from an old one).
//!
//! Request matching: an oracle request is answered when its key (see
//! [`crate::oracle::key`]) equals a recorded request's key — exact match on every
//! determining field, nothing else. The environment is matched by position: the
//! observation of step i, and the action executed at step i must be the one the agent
//! asks for now.

mod env;

pub use env::ReplayEnv;

use crate::core::agent::{Policy, StepRecord};
use crate::core::prompt::Prompts;
use crate::eval::config::{RunConfig, VlmSpec};
use crate::eval::metrics::summarize;
use crate::eval::results::{metrics_of, EpisodeResult, RunResults};
use crate::oracle::detector::{Detection, Detector};
use crate::oracle::env::Frame;
use crate::oracle::key::diff;
use crate::oracle::layer::{Exchange, Layer, LayeredOracles, Request};
use crate::oracle::pointnav::{PointNavAnswer, PointNavPolicy, PointNavRequest};
use crate::oracle::segmenter::{Mask, Segmenter};
use crate::oracle::vlm::{Vlm, VlmError, VlmReply, VlmRequest};
use crate::oracle::{Divergence, DivergenceKind, EpisodeDivergence, OracleError, OracleKind, Oracles};
use crate::run::builtin::builtin_env;
use crate::run::drive::drive;
use crate::run::oracles::OracleSet;
use crate::run::record::record_episode;
use crate::run::{RunError, Trace};
use crate::sim::oracles::{SIM_DETECTOR_ID, SIM_SEGMENTER_ID, SIM_VLM_MODEL};
use crate::trace::schema::OracleMsg;
use crate::trace::TraceError;
use env::{prefetch_frames, PREFETCH_FRAMES};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Arc;

/// The trace's oracle answers, indexed by request key. A key recorded more than once (a
/// failed call asked again: the episode's memo keeps only answers) is served in recorded
/// order, its last exchange from then on.
pub struct Answers<'t> {
    trace: &'t Trace,
    by_key: BTreeMap<&'t str, Vec<&'t OracleMsg>>,
    served: std::sync::Mutex<BTreeMap<&'t str, usize>>,
    step: &'t AtomicU32,
}

impl<'t> Answers<'t> {
    pub fn new(trace: &'t Trace, step: &'t AtomicU32) -> Self {
        let mut by_key: BTreeMap<&str, Vec<&OracleMsg>> = BTreeMap::new();
        for m in &trace.oracles {
            by_key.entry(m.key.as_str()).or_default().push(m);
        }
        Answers { trace, by_key, served: Default::default(), step }
    }

    /// The recorded answer's payload for a request key, or the recorded failure.
    fn lookup(&self, key: &str) -> Option<Result<&'t [u8], String>> {
        let (&key, exchanges) = self.by_key.get_key_value(key)?;
        let mut served = self.served.lock().unwrap_or_else(|p| p.into_inner());
        let n = served.entry(key).or_insert(0);
        let m = exchanges[(*n).min(exchanges.len() - 1)];
        *n += 1;
        Some(match (&m.response, &m.error) {
            (Some(id), _) => self.trace.blob(id).ok_or_else(|| format!("blob {id} is missing from the trace")),
            (None, e) => Err(e.clone().unwrap_or_else(|| "recorded failure".into())),
        })
    }

    /// The report for a request the trace does not hold: against the closest recorded
    /// request of the same oracle (same step first, then the nearest step).
    fn miss(&self, oracle: OracleKind, fields: Value) -> Box<Divergence> {
        let step = self.step.load(Ordering::Relaxed);
        let closest = self
            .trace
            .oracles
            .iter()
            .filter(|m| m.oracle == oracle)
            .min_by_key(|m| (m.step.abs_diff(step), diff(&m.request, &fields).len(), m.step));
        let (recorded, differing_fields) = match closest {
            Some(m) => (m.request.clone(), diff(&m.request, &fields)),
            None => (Value::Null, Vec::new()),
        };
        Box::new(Divergence {
            episode: self.trace.header.episode.id.clone(),
            step,
            kind: DivergenceKind::Oracle(oracle),
            recorded,
            now: fields,
            differing_fields,
        })
    }
}

/// Replay as a [`Layer`]: a request the trace holds is answered from it (its recorded
/// failure too); any other is a divergence — or, in fill mode, goes to the inner oracle
/// and is counted as a miss.
pub struct ReplayLayer<'t> {
    answers: Answers<'t>,
    fill: bool,
    misses: AtomicU32,
}

impl<'t> ReplayLayer<'t> {
    /// Never calls through: a miss is a divergence.
    pub fn replay(answers: Answers<'t>) -> Self {
        ReplayLayer { answers, fill: false, misses: AtomicU32::new(0) }
    }
    /// Calls through for what the trace lacks (fill mode).
    pub fn fill(answers: Answers<'t>) -> Self {
        ReplayLayer { answers, fill: true, misses: AtomicU32::new(0) }
    }
    /// Requests answered by the inner oracles (fill mode).
    pub fn misses(&self) -> u32 {
        self.misses.load(Ordering::Relaxed)
    }
}

impl Layer for ReplayLayer<'_> {
    fn around<X: Exchange>(&self, req: &Request, call: impl FnOnce() -> Result<X::Answer, X::Error>) -> Result<X::Answer, X::Error> {
        match self.answers.lookup(&req.key) {
            Some(Ok(bytes)) => X::decode(bytes),
            Some(Err(e)) => Err(X::recorded_failure(e)),
            None if self.fill => {
                self.misses.fetch_add(1, Ordering::Relaxed);
                call()
            }
            None => Err(X::diverged(self.answers.miss(X::KIND, req.fields.clone()))),
        }
    }
}

/// An oracle of a pure replay: it answers to the id the trace recorded (request keys name
/// it) and is never called — the replay layer answers everything or diverges.
struct Stand {
    id: String,
}

fn not_called() -> OracleError {
    OracleError::Unavailable("a replay calls no oracle".into())
}

impl Vlm for Stand {
    fn model(&self) -> &str {
        &self.id
    }
    fn is_simulated(&self) -> bool {
        true
    }
    fn query(&mut self, _: &VlmRequest) -> Result<VlmReply, VlmError> {
        Err(VlmError::Recorded(not_called().to_string()))
    }
}

impl Detector for Stand {
    fn id(&self) -> &str {
        &self.id
    }
    fn is_simulated(&self) -> bool {
        true
    }
    fn detect(&mut self, _: &Arc<Frame>) -> Result<Vec<Detection>, OracleError> {
        Err(not_called())
    }
}

impl Segmenter for Stand {
    fn id(&self) -> &str {
        &self.id
    }
    fn is_simulated(&self) -> bool {
        true
    }
    fn segment(&mut self, _: &Arc<Frame>, _: [f32; 4]) -> Result<Mask, OracleError> {
        Err(not_called())
    }
}

impl PointNavPolicy for Stand {
    fn id(&self) -> &str {
        &self.id
    }
    fn is_simulated(&self) -> bool {
        true
    }
    fn act(&mut self, _: &PointNavRequest<'_>) -> Result<PointNavAnswer, OracleError> {
        Err(not_called())
    }
}

/// The stand-in oracles of a pure replay, under the trace's recorded ids.
struct RecordedIds {
    vlm: Stand,
    detector: Stand,
    segmenter: Stand,
    pointnav: Stand,
}

impl RecordedIds {
    fn of(trace: &Trace) -> Self {
        let id = |kind, fallback: &str| Stand { id: recorded_model(trace, kind, fallback) };
        RecordedIds {
            vlm: id(OracleKind::Vlm, SIM_VLM_MODEL),
            detector: id(OracleKind::Detector, SIM_DETECTOR_ID),
            segmenter: id(OracleKind::Segmenter, SIM_SEGMENTER_ID),
            pointnav: id(OracleKind::PointNav, "none-recorded"),
        }
    }

    /// As the recording's configuration had them (no VLM for a policy that uses none).
    fn oracles(&mut self, cfg: &RunConfig) -> Oracles<'_> {
        Oracles {
            vlm: if cfg.agent.policy.uses_vlm() { Some(&mut self.vlm) } else { None },
            detector: &mut self.detector,
            segmenter: &mut self.segmenter,
            pointnav: if cfg.agent.learned_pointnav { Some(&mut self.pointnav) } else { None },
        }
    }
}

/// What replaying one trace showed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplayOutcome {
    pub path: String,
    pub id: String,
    pub policy: Policy,
    pub steps: u32,
    pub final_hash: String,
    pub recorded_hash: String,
    pub reproduced: bool,
    pub result: Option<EpisodeResult>,
    pub divergence: Option<Divergence>,
    /// The configuration the trace was recorded with (its header's).
    pub config: RunConfig,
}

/// The model ids the trace's oracles answered as (from its requests).
fn recorded_model(trace: &Trace, oracle: OracleKind, fallback: &str) -> String {
    trace
        .oracles
        .iter()
        .find(|m| m.oracle == oracle)
        .and_then(|m| m.request.get("model"))
        .and_then(|v| v.as_str())
        .unwrap_or(fallback)
        .to_string()
}

fn step_divergence(id: &str, now: &StepRecord, recorded: Option<&StepRecord>) -> Box<Divergence> {
    let now_v = serde_json::to_value(now).unwrap_or(Value::Null);
    let rec_v = recorded.map(|r| serde_json::to_value(r).unwrap_or(Value::Null)).unwrap_or(Value::Null);
    let mut fields = diff(&rec_v, &now_v);
    // The hash differs whenever anything does; name it only when nothing else differs.
    if fields.len() > 1 {
        fields.retain(|f| f.field != "hash");
    }
    Box::new(Divergence {
        episode: id.into(),
        step: now.step,
        kind: DivergenceKind::Episode(if recorded.is_some() { EpisodeDivergence::StateHash } else { EpisodeDivergence::Length }),
        recorded: rec_v,
        now: now_v,
        differing_fields: fields,
    })
}

/// Replays a complete trace with the current code (`prompts` overrides the recorded
/// templates). Errors only for an unusable trace; a divergence is an outcome.
pub fn replay_trace(trace: &Trace, prompts: Option<Arc<Prompts>>) -> Result<ReplayOutcome, TraceError> {
    if let Some(why) = trace.incompleteness() {
        return Err(TraceError::Invalid { path: trace.path.clone(), message: format!("partial trace, not replayable as a whole: {why}") });
    }
    let step = AtomicU32::new(0);
    // A second thread reads, decompresses and decodes the frames ahead of the agent (and
    // hashes each RGB frame for the request keys), so reading overlaps the agent's work.
    let (tx, rx) = std::sync::mpsc::sync_channel(PREFETCH_FRAMES);
    std::thread::scope(|s| {
        s.spawn(move || prefetch_frames(trace, tx));
        let env = ReplayEnv::new(trace, &step)?.prefetched(rx);
        replay_with(trace, prompts, &step, env)
    })
}

fn replay_with(
    trace: &Trace,
    prompts: Option<Arc<Prompts>>,
    step: &AtomicU32,
    mut env: ReplayEnv<'_>,
) -> Result<ReplayOutcome, TraceError> {
    let cfg: &RunConfig = &trace.header.config;
    let spec = &trace.header.episode;
    let prompts = prompts.unwrap_or_else(|| Arc::new(trace.header.prompts.clone()));
    let layer = ReplayLayer::replay(Answers::new(trace, step));
    let mut ids = RecordedIds::of(trace);
    let recorded_hash = trace.footer.as_ref().map(|f| f.final_hash.clone()).unwrap_or_default();
    let mut i = 0usize;
    let mut last_hash = String::new();
    let mut replayed = LayeredOracles::new(&layer, ids.oracles(cfg));
    let r = drive(cfg, &prompts, spec, &mut env, replayed.oracles(), |rec, _| {
        let recorded = trace.steps.get(i);
        i += 1;
        last_hash = rec.hash.clone();
        match recorded {
            Some(r) if r.hash == rec.hash => Ok(()),
            other => Err(RunError::Diverged(step_divergence(&spec.id, rec, other))),
        }
    });
    let mk = |steps: u32, final_hash: String, result: Option<EpisodeResult>, divergence: Option<Divergence>| ReplayOutcome {
        path: trace.path.clone(),
        id: spec.id.clone(),
        policy: cfg.agent.policy,
        steps,
        reproduced: divergence.is_none() && final_hash == recorded_hash,
        final_hash,
        recorded_hash: recorded_hash.clone(),
        result,
        divergence,
        config: cfg.clone(),
    };
    match r {
        Ok((result, agent)) => {
            if i < trace.steps.len() {
                let d = Divergence {
                    episode: spec.id.clone(),
                    step: i as u32,
                    kind: DivergenceKind::Episode(EpisodeDivergence::Length),
                    recorded: Value::from(format!("{} steps", trace.steps.len())),
                    now: Value::from(format!("the agent stopped after {i} steps")),
                    differing_fields: Vec::new(),
                };
                return Ok(mk(i as u32, agent.hash_hex(), None, Some(d)));
            }
            Ok(mk(i as u32, agent.hash_hex(), Some(result), None))
        }
        Err(e) => match e.divergence() {
            Some(d) => Ok(mk(i as u32, last_hash, None, Some(d.clone()))),
            None => Err(TraceError::Invalid { path: trace.path.clone(), message: format!("replay failed: {e}") }),
        },
    }
}

/// Fill mode for one builtin trace: serves what `t` holds, asks the configured oracles
/// (simulated, or `vlm` instead of the recorded VLM) only for the rest, and writes the new
/// trace to `dest`. The outcome counts the new answers.
pub fn fill_trace(t: &Trace, prompts: Option<Arc<Prompts>>, vlm: Option<&VlmSpec>, dest: &Path) -> Result<(ReplayOutcome, u32), RunError> {
    let prompts = prompts.unwrap_or_else(|| Arc::new(t.header.prompts.clone()));
    let mut cfg = t.header.config.clone();
    if let Some(v) = vlm {
        cfg.vlm = v.clone();
    }
    let spec = &t.header.episode;
    let mut o = OracleSet::new(&cfg, &spec.id)?;
    let (env, _) = builtin_env(&cfg, spec);
    let rec = record_episode(&cfg, &prompts, spec, env, o.borrow(&cfg), dest, Some(t))?;
    let outcome = ReplayOutcome {
        path: dest.display().to_string(),
        id: spec.id.clone(),
        policy: cfg.agent.policy,
        steps: rec.result.steps,
        final_hash: rec.result.final_hash.clone(),
        recorded_hash: t.footer.as_ref().map(|f| f.final_hash.clone()).unwrap_or_default(),
        reproduced: true,
        result: Some(rec.result),
        divergence: None,
        config: cfg,
    };
    Ok((outcome, rec.misses))
}

/// The replayed results as `run` reports them: one [`RunResults`] per policy (in policy
/// order), each with the configuration its traces were recorded with. Outcomes without a
/// result (diverged) are not in them.
pub fn results_by_policy(outcomes: &[ReplayOutcome]) -> Vec<RunResults> {
    let mut policies: Vec<Policy> = outcomes.iter().filter(|o| o.result.is_some()).map(|o| o.policy).collect();
    policies.sort();
    policies.dedup();
    policies
        .into_iter()
        .filter_map(|p| {
            let eps: Vec<EpisodeResult> = outcomes.iter().filter_map(|o| o.result.clone()).filter(|r| r.policy == p).collect();
            let items: Vec<_> = eps.iter().map(|r| (r.target, metrics_of(r))).collect();
            let cfg = outcomes.iter().find(|o| o.policy == p)?.config.clone();
            Some(RunResults { summary: summarize(&items), episodes: eps, config: cfg, episode_set: "replay".into() })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::read_trace;

    fn shipped() -> Trace {
        read_trace(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/traces/builtin-2024-0010.full.mcap"))).unwrap()
    }

    #[test]
    fn a_key_recorded_twice_is_served_in_recorded_order() {
        // A call that failed and was asked again (the memo keeps only answers): the first
        // ask gets the failure, every later one the answer, as in the recording.
        let mut t = shipped();
        let i = t.oracles.iter().position(|m| m.oracle == OracleKind::Vlm && m.response.is_some()).unwrap();
        let mut failed = t.oracles[i].clone();
        failed.response = None;
        failed.error = Some("VLM at http://x: timed out".into());
        t.oracles.insert(i, failed);
        let step = AtomicU32::new(0);
        let answers = Answers::new(&t, &step);
        let key = t.oracles[i].key.clone();
        assert_eq!(answers.lookup(&key).unwrap().unwrap_err(), "VLM at http://x: timed out");
        let reply = answers.lookup(&key).unwrap().unwrap();
        assert_eq!(Some(reply), t.blob(t.oracles[i + 1].response.as_ref().unwrap()));
        assert!(answers.lookup(&key).unwrap().is_ok());
    }
}
