//! Episode sets: every episode of a set run (or recorded) in parallel, in any world,
//! results in episode order.

use crate::eval::config::RunConfig;
use crate::eval::episodes::{EpisodeSet, EpisodeSpec};
use crate::eval::metrics::summarize;
use crate::eval::results::{metrics_of, EpisodeResult, RunResults};
use crate::oracle::env::Env;
use crate::run::drive::run_episode;
use crate::run::journal::Journal;
use crate::run::oracle_set::OracleSet;
use crate::run::record::record_episode;
use crate::run::RunContext;
use crate::run::{Artifacts, RunError};
use crate::sim::Scene;
use std::path::Path;
use std::sync::Arc;

/// Where a set's episodes run: it opens each episode's environment.
pub trait World: Sync {
    type Env: Env;
    /// The episode's environment, and the house to draw pictures on when the world has one.
    fn open(&self, cfg: &RunConfig, spec: &EpisodeSpec) -> Result<(Self::Env, Option<Arc<Scene>>), RunError>;
    /// Whether an episode the environment fails in becomes a failed result (with the
    /// cause) and the set goes on, instead of ending the set.
    fn keep_going(&self) -> bool {
        false
    }
}

/// The trace file of an episode: `<episode id>.<policy>.mcap`.
pub fn trace_file_name(id: &str, policy: crate::core::agent::Policy) -> String {
    format!("{id}.{policy}.mcap")
}

/// One episode in `world` with the configured oracles; recorded into `record` (a
/// directory) when given, the trace naming the explicit `options` behind `cfg`.
pub fn run_one<W: World>(
    world: &W,
    ctx: RunContext<'_>,
    spec: &EpisodeSpec,
    record: Option<&Path>,
) -> Result<(EpisodeResult, Artifacts), RunError> {
    let RunContext { cfg, prompts, .. } = ctx;
    let mut o = OracleSet::new(cfg, &spec.id)?;
    let (mut env, scene) = world.open(cfg, spec)?;
    let (result, agent, true_path, last, top_down) = match record {
        Some(dir) => {
            let path = dir.join(trace_file_name(&spec.id, cfg.agent.policy));
            let r = record_episode(ctx, spec, env, o.borrow(cfg), &path, None)?;
            (r.result, r.agent, r.true_path, r.last, r.top_down)
        }
        None => {
            let (result, agent, path, last) = run_episode(cfg, prompts, spec, &mut env, o.borrow(cfg))?;
            (result, agent, path, last, env.top_down())
        }
    };
    // The start is where the path begins, in the env's frame: the world's start pose for the
    // builtin houses, the origin for an exec env (whose poses are start-relative), so the
    // start, the path and the agent's map are drawn in one frame.
    let start = true_path.first().copied().unwrap_or(spec.start);
    Ok((result, Artifacts { true_path, agent, scene, start, last, path_is_odometry: false, top_down }))
}

/// Where a set's episodes go besides its results.
#[derive(Clone, Copy, Default)]
pub struct Outputs<'a> {
    /// Record each episode into this directory.
    pub record: Option<&'a Path>,
    /// Journal each finished episode here; episodes it holds already are not run again
    /// (when recording, only if their trace is complete).
    pub journal: Option<&'a Journal>,
}

/// Whether the trace at `path` is there and complete.
fn complete_trace(path: &Path) -> bool {
    crate::run::read_trace(path).is_ok_and(|t| t.is_complete())
}

/// How many episodes a set keeps in progress for `threads` CPU threads
/// ([`crate::run::sched::in_progress`]; a policy that asks no VLM waits on none).
pub fn episodes_in_progress(cfg: &RunConfig, threads: usize) -> usize {
    let live = match &cfg.vlm {
        crate::eval::config::VlmSpec::Http(h) if cfg.agent.policy.uses_vlm() => Some(h),
        _ => None,
    };
    crate::run::sched::in_progress(threads, live)
}

/// Runs a set in parallel, at most `threads` episodes computing at once and
/// [`episodes_in_progress`] of them in progress (see [`crate::run::sched`]); results in
/// episode order. `on_done` sees
/// each episode as it finishes (progress, pictures). After a stop was asked for
/// ([`crate::run::journal::STOP`]) no episode starts; the set then ends with
/// [`RunError::Stopped`], every finished episode journaled.
pub fn run_set<W: World>(
    world: &W,
    ctx: RunContext<'_>,
    set: &EpisodeSet,
    threads: usize,
    out: Outputs<'_>,
    on_done: &(dyn Fn(&EpisodeResult, &Artifacts) -> Result<(), RunError> + Sync),
) -> Result<RunResults, RunError> {
    let RunContext { cfg, prompts, .. } = ctx;
    let slots = crate::run::sched::CpuSlots::new(threads);
    let workers = episodes_in_progress(cfg, threads);
    let results: Vec<Result<Option<EpisodeResult>, RunError>> = crate::run::sched::run_jobs(set.episodes.len(), workers, &slots, |i| {
        let spec = &set.episodes[i];
        if let Some(r) = out.journal.and_then(|j| j.done(i)) {
            let trace = out.record.map(|d| d.join(trace_file_name(&spec.id, cfg.agent.policy)));
            if trace.as_deref().is_none_or(complete_trace) {
                return Ok(Some(r.clone()));
            }
        }
        if crate::run::journal::stopping() {
            return Ok(None);
        }
        let (r, art) = match run_one(world, ctx, spec, out.record) {
            Ok(x) => x,
            // A stop cut this episode short (its live request was given up): no result;
            // it runs again on --resume.
            Err(e) if crate::run::journal::stopping() => {
                tracing::debug!(episode = %spec.id, "stopped before it finished: {e}");
                return Ok(None);
            }
            Err(e @ RunError::Env { .. }) if world.keep_going() => {
                tracing::warn!(episode = %spec.id, "the environment failed; recorded as a failed episode: {e}");
                let agent = crate::core::Agent::new(cfg.agent.clone(), spec.target, cfg.camera, prompts.clone());
                let art = Artifacts {
                    true_path: vec![spec.start],
                    agent,
                    scene: None,
                    start: spec.start,
                    last: None,
                    path_is_odometry: false,
                    top_down: None,
                };
                (EpisodeResult::env_failure(spec, cfg.agent.policy, e.to_string()), art)
            }
            Err(e) => return Err(e),
        };
        on_done(&r, &art)?;
        crate::run::map_pool::give_back(art.agent);
        if let Some(j) = out.journal {
            j.append(i, &r)?;
        }
        Ok(Some(r))
    });
    let results = results.into_iter().collect::<Result<Vec<_>, _>>()?;
    let done = results.iter().filter(|r| r.is_some()).count();
    if done < results.len() {
        return Err(RunError::Stopped { done, total: results.len() });
    }
    let episodes: Vec<EpisodeResult> = results.into_iter().flatten().collect();
    let items: Vec<_> = episodes.iter().map(|e| (e.target, metrics_of(e))).collect();
    Ok(RunResults { fingerprint: None, summary: summarize(&items), episodes, config: cfg.clone(), episode_set: set.source.clone() })
}
