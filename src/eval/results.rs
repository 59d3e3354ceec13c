//! What a run produced: each episode's result and a run's results with their summary.

use crate::core::agent::Policy;
use crate::eval::config::RunConfig;
use crate::eval::failure::{Breakdown, Evidence, FailureCause};
use crate::eval::metrics::{EpisodeMetrics, Summary};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ParseCounts {
    pub ok: u32,
    pub partial: u32,
    pub unparseable: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    pub id: String,
    pub scene_seed: u64,
    pub target: crate::task::Category,
    pub policy: Policy,
    pub success: bool,
    pub spl: f64,
    pub soft_spl: f64,
    pub steps: u32,
    pub path_length: f64,
    pub distance_to_goal: f64,
    pub geodesic_distance: f64,
    pub called_stop: bool,
    pub vlm_queries: u32,
    pub vlm_parse: ParseCounts,
    pub verifications_rejected: u32,
    pub fallbacks: u32,
    pub collisions: u32,
    /// VLM queries that failed and were skipped (`--on-vlm-error skip`): the episode went
    /// on without their guidance.
    #[serde(default)]
    pub vlm_errors: u32,
    /// The environment's own metrics (`--sim exec:`: e.g. Habitat's success, spl,
    /// distance_to_goal), beside histnav's; empty for the builtin world.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub env_metrics: std::collections::BTreeMap<String, f64>,
    /// Why the environment failed in this episode (`--on-env-error skip`): it counts as a
    /// failure.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub env_error: Option<String>,
    /// Steps at which the action history oscillated (core::history's rules).
    #[serde(default)]
    pub oscillating_steps: u32,
    /// Whether target pixels were ever in a frame (the env's ground truth); absent when
    /// the env does not report it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub saw_target: Option<bool>,
    /// Why the episode failed (docs/metrics.md, "Failure causes"); absent for a success.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure_cause: Option<crate::eval::failure::FailureCause>,
    /// For a failed stop, what the world showed in the box the agent last approached:
    /// "chair #3" (the env's semantics of that frame), or why it cannot say.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub taken_for: Option<String>,
    /// The agent stopped because exploration ran out: no frontier was left to explore (not
    /// a detection it approached).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub exploration_exhausted: bool,
    pub final_hash: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunResults {
    /// The run's fingerprint ([`crate::eval::fingerprint`]): which run these numbers are
    /// of. Absent only for results that no run wrote to a file (a replay's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fingerprint: Option<String>,
    pub summary: Summary,
    pub episodes: Vec<EpisodeResult>,
    pub config: RunConfig,
    pub episode_set: String,
}

impl EpisodeResult {
    /// A failed episode: the environment failed (`cause`) before it ended.
    pub fn env_failure(spec: &crate::eval::episodes::EpisodeSpec, policy: Policy, cause: String) -> EpisodeResult {
        EpisodeResult {
            id: spec.id.clone(),
            scene_seed: spec.scene_seed,
            target: spec.target,
            policy,
            success: false,
            spl: 0.0,
            soft_spl: 0.0,
            steps: 0,
            path_length: 0.0,
            distance_to_goal: spec.geodesic_distance,
            geodesic_distance: spec.geodesic_distance,
            called_stop: false,
            vlm_queries: 0,
            vlm_parse: ParseCounts::default(),
            verifications_rejected: 0,
            fallbacks: 0,
            collisions: 0,
            vlm_errors: 0,
            env_metrics: Default::default(),
            env_error: Some(cause),
            oscillating_steps: 0,
            saw_target: None,
            failure_cause: Some(crate::eval::failure::FailureCause::EnvError),
            taken_for: None,
            exploration_exhausted: false,
            final_hash: String::new(),
        }
    }
    /// The failure cause: the recorded one, or for a results file from before causes were
    /// named, the rules' (docs/metrics.md).
    pub fn cause(&self) -> Option<crate::eval::failure::FailureCause> {
        self.failure_cause.or_else(|| crate::eval::failure::classify(&self.evidence()))
    }
    /// The result with its failure cause named by the rules of docs/metrics.md.
    pub fn with_failure_cause(mut self) -> EpisodeResult {
        self.failure_cause = crate::eval::failure::classify(&self.evidence());
        self
    }
}

/// The metrics of an episode result.
pub fn metrics_of(e: &EpisodeResult) -> EpisodeMetrics {
    EpisodeMetrics {
        success: e.success,
        spl: e.spl,
        soft_spl: e.soft_spl,
        distance_to_goal: e.distance_to_goal,
        path_length: e.path_length,
        steps: e.steps,
        geodesic_distance: e.geodesic_distance,
        called_stop: e.called_stop,
    }
}

impl EpisodeResult {
    /// What the failure rules (eval::failure) read of this result.
    pub fn evidence(&self) -> Evidence {
        let e = self;
        Evidence {
            success: e.success,
            env_error: e.env_error.is_some(),
            called_stop: e.called_stop,
            steps: e.steps,
            distance_to_goal: e.distance_to_goal,
            vlm_queries: e.vlm_queries,
            vlm_errors: e.vlm_errors,
            oscillating_steps: e.oscillating_steps,
            saw_target: e.saw_target,
            // `taken_for` is "<class> #<instance>" when the env showed an object there.
            approached_target: e.taken_for.as_deref().and_then(|t| t.split_once(" #")).map(|(class, _)| class == e.target.as_str()),
            exploration_exhausted: e.exploration_exhausted,
        }
    }
}

/// How a set of results failed: the count of each failure cause (eval::failure).
pub fn breakdown<'a>(episodes: impl IntoIterator<Item = &'a EpisodeResult>) -> Breakdown {
    let mut b = Breakdown::default();
    let mut counts = [0usize; FailureCause::ALL.len()];
    for e in episodes {
        b.episodes += 1;
        if let Some(c) = e.cause() {
            b.failures += 1;
            counts[FailureCause::ALL.iter().position(|x| *x == c).unwrap_or(0)] += 1;
            b.never_saw_target += (e.saw_target == Some(false)) as usize;
        }
    }
    b.causes = FailureCause::ALL.iter().zip(counts).filter(|(_, n)| *n > 0).map(|(c, n)| (*c, n)).collect();
    b
}
