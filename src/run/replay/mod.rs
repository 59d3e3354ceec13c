//! Replay: the trace's answers as a [`Layer`], the recorded environment ([`ReplayEnv`],
//! in `env`), the driver that replays one trace verifying every step's state hash, the
//! review that checks it against today's configuration ([`today`]) and continues a
//! diverged episode, and the fill driver, which records a new trace from an old one.
//!
//! Request matching: an oracle request is answered when its key (see
//! [`crate::oracle::key`]) equals a recorded request's key — exact match on every
//! determining field, nothing else. The environment is matched by position: the
//! observation of step i, and the action executed at step i must be the one the agent
//! asks for now.

mod env;
pub mod today;

pub use crate::run::answers::{Answers, Misses, ReplayLayer};
pub use env::ReplayEnv;
pub use today::{Basis, Replaying};

use crate::core::agent::{Agent, Policy, StepRecord};
use crate::core::prompt::Prompts;
use crate::eval::config::{RunConfig, VlmSpec};
use crate::eval::metrics::summarize;
use crate::eval::results::{metrics_of, EpisodeResult, RunResults};
use crate::oracle::detector::{Detection, Detector};
use crate::oracle::env::Frame;
use crate::oracle::key::diff;
use crate::oracle::layer::LayeredOracles;
use crate::oracle::pointnav::{PointNavAnswer, PointNavPolicy, PointNavRequest};
use crate::oracle::segmenter::{Mask, Segmenter};
use crate::oracle::vlm::{Vlm, VlmError, VlmReply, VlmRequest};
use crate::oracle::{Divergence, DivergenceKind, EpisodeDivergence, OracleError, OracleKind, Oracles};
use crate::run::builtin::builtin_env;
use crate::run::drive::{drive, drive_observed, StepView};
use crate::run::oracles::OracleSet;
use crate::run::record::record_episode;
use crate::run::{RunError, Trace};
use crate::sim::oracles::{SIM_DETECTOR_ID, SIM_SEGMENTER_ID, SIM_VLM_MODEL};
use crate::trace::TraceError;
use env::{prefetch_frames, PREFETCH_FRAMES};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::Path;
use std::sync::atomic::AtomicU32;
use std::sync::Arc;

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
    // Each differing leaf by its path (`vlm.0.scores.go_forward`), when a step was recorded.
    let mut fields = Vec::new();
    match recorded {
        Some(_) => {
            crate::oracle::key::leaf_diff("", &rec_v, &now_v, &mut fields);
            for f in &mut fields {
                f.field = f.field.trim_start_matches('.').to_string();
            }
        }
        None => fields = diff(&rec_v, &now_v),
    }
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
    replay_trace_observed(trace, prompts, &mut |_, _| {}).map(|(o, _)| o)
}

/// [`replay_trace`], showing `observe` every replayed step with the agent and its
/// observation, and giving back the agent as the episode left it (none on a divergence):
/// pictures and exports from a trace, nothing re-run.
pub fn replay_trace_observed(
    trace: &Trace,
    prompts: Option<Arc<Prompts>>,
    observe: &mut dyn FnMut(&StepRecord, &StepView<'_>),
) -> Result<(ReplayOutcome, Option<Agent>), TraceError> {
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
        replay_with(trace, prompts, &step, env, observe)
    })
}

fn replay_with(
    trace: &Trace,
    prompts: Option<Arc<Prompts>>,
    step: &AtomicU32,
    mut env: ReplayEnv<'_>,
    observe: &mut dyn FnMut(&StepRecord, &StepView<'_>),
) -> Result<(ReplayOutcome, Option<Agent>), TraceError> {
    let cfg: &RunConfig = &trace.header.config;
    let spec = &trace.header.episode;
    let prompts = prompts.unwrap_or_else(|| Arc::new(trace.header.prompts.clone()));
    let layer = ReplayLayer::replay(Answers::new(trace, step));
    let mut ids = RecordedIds::of(trace);
    let recorded_hash = trace.footer.as_ref().map(|f| f.final_hash.clone()).unwrap_or_default();
    let mut i = 0usize;
    let mut last_hash = String::new();
    let mut replayed = LayeredOracles::new(&layer, ids.oracles(cfg));
    let r = drive_observed(cfg, &prompts, spec, &mut env, replayed.oracles(), |rec, view| {
        let recorded = trace.steps.get(i);
        i += 1;
        last_hash = rec.hash.clone();
        match recorded {
            Some(r) if r.hash == rec.hash => {
                observe(rec, view);
                Ok(())
            }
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
                return Ok((mk(i as u32, agent.hash_hex(), None, Some(d)), None));
            }
            // What the recording's frames showed in a pursued box (their semantics, which
            // a replay's frames lack) is the recording's.
            let recorded = trace.footer.as_ref().and_then(|f| f.result.as_ref());
            let result = EpisodeResult { taken_for: recorded.map_or(result.taken_for.clone(), |r| r.taken_for.clone()), ..result };
            Ok((mk(i as u32, agent.hash_hex(), Some(result), None), Some(agent)))
        }
        Err(e) => match e.divergence() {
            Some(d) => Ok((mk(i as u32, last_hash, None, Some(d.clone())), None)),
            None => Err(TraceError::Invalid { path: trace.path.clone(), message: format!("replay failed: {e}") }),
        },
    }
}

/// What a review of one trace found: the replay's outcome against today's configuration
/// (or the recorded one), and for a diverged episode today's outcome, continued from the
/// divergence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Review {
    pub outcome: ReplayOutcome,
    /// What the replay was checked against when it was not today's rebuild, in words.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub basis: Option<String>,
    /// The recorded result (the trace's footer).
    pub recorded: Option<EpisodeResult>,
    /// A diverged episode run on with today's code in the builtin world: answers the trace
    /// holds are served from it, the rest asked of the simulated oracles (or the live
    /// ones, when asked for).
    pub continued: Option<EpisodeResult>,
    /// Why a diverged episode was not continued.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub not_continued: Option<String>,
}

/// Whether every oracle of `cfg` is simulated.
fn simulated_oracles(cfg: &RunConfig) -> bool {
    matches!(cfg.vlm, VlmSpec::Simulated(_))
        && cfg.detector_model.is_none()
        && cfg.segmenter_model.is_none()
        && cfg.pointnav_model.is_none()
}

/// Replays `t` against `how`'s configuration and prompts and, when it diverges, runs the
/// episode on with today's code ([`Review::continued`]). `live` lets a trace recorded with
/// live oracles be continued against them (they must be reachable).
pub fn review_trace(t: &Trace, how: &Replaying, live: bool) -> Result<Review, TraceError> {
    let basis = how.basis(t);
    let recorded = t.footer.as_ref().and_then(|f| f.result.clone());
    let outcome = match today::changes(t, &basis) {
        Some(d) => {
            if let Some(why) = t.incompleteness() {
                return Err(TraceError::Invalid {
                    path: t.path.clone(),
                    message: format!("partial trace, not replayable as a whole: {why}"),
                });
            }
            ReplayOutcome {
                path: t.path.clone(),
                id: t.header.episode.id.clone(),
                policy: t.header.config.agent.policy,
                steps: 0,
                final_hash: String::new(),
                recorded_hash: t.footer.as_ref().map(|f| f.final_hash.clone()).unwrap_or_default(),
                reproduced: false,
                result: None,
                divergence: Some(*d),
                config: t.header.config.clone(),
            }
        }
        None => replay_trace(t, Some(basis.prompts.clone()))?,
    };
    let (mut continued, mut not_continued) = (None, None);
    if outcome.divergence.is_some() {
        if !basis.cfg.is_builtin() {
            not_continued = Some(format!("recorded in {}, which only that simulator can continue", basis.cfg.sim));
        } else if !simulated_oracles(&basis.cfg) && !live {
            not_continued = Some("recorded with live oracles: pass --continue-live to ask them".into());
        } else {
            match continue_episode(t, &basis) {
                Ok(r) => continued = Some(r),
                Err(e) => not_continued = Some(format!("could not be continued: {e}")),
            }
        }
    }
    Ok(Review { outcome, basis: basis.note, recorded, continued, not_continued })
}

/// Runs the episode of `t` with today's code and `basis`, in the builtin world, answering
/// from the trace where it can and from the configured oracles otherwise. Writes nothing.
pub fn continue_episode(t: &Trace, basis: &Basis) -> Result<EpisodeResult, RunError> {
    let (cfg, spec) = (&basis.cfg, &t.header.episode);
    let mut o = OracleSet::new(cfg, &spec.id)?;
    let (mut env, _) = builtin_env(cfg, spec);
    let step = AtomicU32::new(0);
    let layer = ReplayLayer::fill(Answers::new(t, &step));
    let mut filled = LayeredOracles::new(&layer, o.borrow(cfg));
    let (result, _) = drive(cfg, &basis.prompts, spec, &mut env, filled.oracles(), |_, _| Ok(()))?;
    Ok(result)
}

/// An episode's outcome in a few words: "success in 69 steps", "failure at 500 steps".
pub fn in_words(r: &EpisodeResult) -> String {
    if r.success {
        format!("success in {} steps", r.steps)
    } else {
        format!("failure at {} steps", r.steps)
    }
}

impl Review {
    /// One line for the review summary: the episode, policy and file, and what became of it.
    pub fn line(&self) -> String {
        let o = &self.outcome;
        let who = format!("{} {} ({})", o.id, o.policy, o.path);
        let Some(d) = &o.divergence else {
            return format!("{who}: reproduced{}", self.recorded.as_ref().map(|r| format!(", {}", in_words(r))).unwrap_or_default());
        };
        let fields: Vec<&str> = d.differing_fields.iter().map(|f| f.field.as_str()).collect();
        let what = if fields.is_empty() { d.kind.to_string() } else { format!("{}: {}", d.kind, fields.join(", ")) };
        let was = self.recorded.as_ref().map(in_words).unwrap_or_else(|| "no recorded result".into());
        let now = match (&self.continued, &self.not_continued) {
            (Some(r), _) => in_words(r),
            (None, Some(why)) => format!("not continued ({why})"),
            (None, None) => "not continued".into(),
        };
        format!("{who}: diverged at step {} ({what}); {was} → {now}", d.step)
    }
}

/// Fill mode for one builtin trace: serves what `t` holds, asks the configured oracles
/// (simulated, or `vlm` instead of the recorded VLM) only for the rest, and writes the new
/// trace to `dest` with `basis`'s configuration and prompts. Its header keeps the recorded
/// options (with `vlm` and `prompts_dir` as given now). Returns the outcome and how many
/// requests were answered by the oracles rather than the trace.
pub fn fill_trace(
    t: &Trace,
    basis: &Basis,
    vlm: Option<&VlmSpec>,
    prompts_dir: Option<String>,
    dest: &Path,
) -> Result<(ReplayOutcome, Misses), RunError> {
    let prompts = basis.prompts.clone();
    let mut cfg = basis.cfg.clone();
    let mut options = t.header.options.clone();
    if let Some(v) = vlm {
        cfg.vlm = v.clone();
        if let Some(o) = options.as_mut() {
            o.vlm = match v {
                VlmSpec::Http(h) => Some(h.clone()),
                VlmSpec::Simulated(_) => None,
            };
        }
    }
    if let (Some(o), Some(dir)) = (options.as_mut(), prompts_dir) {
        o.prompts_dir = Some(dir);
    }
    let spec = &t.header.episode;
    let mut o = OracleSet::new(&cfg, &spec.id)?;
    let (env, _) = builtin_env(&cfg, spec);
    let rec = record_episode(&cfg, options.as_ref(), &prompts, spec, env, o.borrow(&cfg), dest, Some(t))?;
    let outcome = ReplayOutcome {
        path: dest.display().to_string(),
        id: spec.id.clone(),
        policy: cfg.agent.policy,
        steps: rec.result.steps,
        final_hash: rec.result.final_hash.clone(),
        recorded_hash: t.footer.as_ref().map(|f| f.final_hash.clone()).unwrap_or_default(),
        reproduced: rec.misses.total() == 0 && t.footer.as_ref().is_some_and(|f| f.final_hash == rec.result.final_hash),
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
            Some(RunResults { fingerprint: None, summary: summarize(&items), episodes: eps, config: cfg, episode_set: "replay".into() })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::read_trace;

    fn shipped() -> Trace {
        read_trace(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/traces/builtin-2024-0019.full.mcap"))).unwrap()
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
        assert_eq!(answers.lookup(&key).unwrap().unwrap_err().to_string(), "VLM at http://x: timed out");
        let reply = answers.lookup(&key).unwrap().unwrap();
        assert_eq!(Some(reply), t.blob(t.oracles[i + 1].response.as_ref().unwrap()));
        assert!(answers.lookup(&key).unwrap().is_ok());
    }
}
