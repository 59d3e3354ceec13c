//! The replay driver: one trace re-run with the current code against its recorded
//! environment ([`super::env::ReplayEnv`]) and answers ([`ReplayLayer`]), every step's
//! state hash checked against the recording; a difference is a [`Divergence`] naming the
//! step and the fields, an outcome rather than an error.

use super::env::{prefetch_frames, ReplayEnv, PREFETCH_FRAMES};
use super::stand::RecordedIds;
use crate::core::agent::{Agent, Policy, StepRecord};
use crate::core::prompt::Prompts;
use crate::eval::config::RunConfig;
use crate::eval::metrics::summarize;
use crate::eval::results::{metrics_of, EpisodeResult, RunResults};
use crate::oracle::key::diff;
use crate::oracle::layer::LayeredOracles;
use crate::oracle::{Divergence, DivergenceKind, EpisodeDivergence};
use crate::run::answers::{Answers, ReplayLayer};
use crate::run::drive::{drive_observed, StepView};
use crate::run::{RunError, Trace};
use crate::trace::TraceError;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::sync::atomic::AtomicU32;
use std::sync::Arc;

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
