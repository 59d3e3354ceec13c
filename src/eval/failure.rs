//! Why an episode failed: one cause per failed episode, from the environment's ground
//! truth and the episode's own counts, by the rules of docs/metrics.md ("Failure causes").
//!
//! The causes follow VLFM's failure analysis (a stop on something that is not the target,
//! a stop near the target but outside the success distance, running out of steps after
//! the target was in view or without ever seeing it) and add two of ours: a timeout
//! dominated by oscillation (the failure the paper's history is meant to prevent, §II-C)
//! and an episode that lost most of its VLM guidance to errors. The rules are checked in
//! a fixed order; the first that holds names the cause. Nothing here feeds the agent.

use serde::{Deserialize, Serialize};

/// A stop this close to the success region (geodesic, metres) is "near the target": with
/// the 1.0 m success distance, within about 2 m of the object.
pub const NEAR_TARGET_M: f64 = 1.0;

/// The causes, in the order their rules are checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureCause {
    /// The environment failed during the episode (`--on-env-error skip`).
    EnvError,
    /// At least half of the episode's VLM queries failed (`--on-vlm-error skip`).
    VlmErrors,
    /// Stopped more than [`NEAR_TARGET_M`] from the success region: something else was
    /// taken for the target.
    FalsePositiveStop,
    /// Stopped because exploration ran out (no frontier left), away from the goal.
    ExplorationExhausted,
    /// Stopped within [`NEAR_TARGET_M`] of the success region, but outside it.
    StoppedNearTarget,
    /// Stopped farther than [`NEAR_TARGET_M`] from the success region while approaching
    /// the target itself (the box it pursued showed the target): the approach stopped
    /// short of it or went past it — not a false detection.
    ApproachStoppedShort,
    /// Ran out of steps with at least half of them oscillating (core::history's rules).
    OscillationTimeout,
    /// Ran out of steps after the target had been in view.
    TimeoutAfterSeeingTarget,
    /// Ran out of steps, the target never in view.
    TimeoutNeverSawTarget,
    /// Ran out of steps; the environment does not report whether the target was in view.
    Timeout,
}

impl FailureCause {
    pub const ALL: [FailureCause; 10] = [
        FailureCause::EnvError,
        FailureCause::VlmErrors,
        FailureCause::ExplorationExhausted,
        FailureCause::FalsePositiveStop,
        FailureCause::StoppedNearTarget,
        FailureCause::ApproachStoppedShort,
        FailureCause::OscillationTimeout,
        FailureCause::TimeoutAfterSeeingTarget,
        FailureCause::TimeoutNeverSawTarget,
        FailureCause::Timeout,
    ];
    pub fn as_str(self) -> &'static str {
        match self {
            FailureCause::EnvError => "env_error",
            FailureCause::VlmErrors => "vlm_errors",
            FailureCause::FalsePositiveStop => "false_positive_stop",
            FailureCause::ExplorationExhausted => "exploration_exhausted",
            FailureCause::StoppedNearTarget => "stopped_near_target",
            FailureCause::ApproachStoppedShort => "approach_stopped_short",
            FailureCause::OscillationTimeout => "oscillation_timeout",
            FailureCause::TimeoutAfterSeeingTarget => "timeout_after_seeing_target",
            FailureCause::TimeoutNeverSawTarget => "timeout_never_saw_target",
            FailureCause::Timeout => "timeout",
        }
    }
    /// In words, for pictures and reports.
    pub fn in_words(self) -> &'static str {
        match self {
            FailureCause::EnvError => "the environment failed",
            FailureCause::VlmErrors => "most VLM queries failed",
            FailureCause::FalsePositiveStop => "stopped at something that is not the target",
            FailureCause::ExplorationExhausted => "stopped: no frontier left to explore",
            FailureCause::StoppedNearTarget => "stopped near the target, outside 1 m",
            FailureCause::ApproachStoppedShort => "approached the target but stopped short of it or past it",
            FailureCause::OscillationTimeout => "ran out of steps, mostly oscillating",
            FailureCause::TimeoutAfterSeeingTarget => "ran out of steps after seeing the target",
            FailureCause::TimeoutNeverSawTarget => "ran out of steps, never saw the target",
            FailureCause::Timeout => "ran out of steps",
        }
    }
}

impl std::fmt::Display for FailureCause {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What the rules read: the episode's counts and the environment's ground truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evidence {
    pub success: bool,
    pub env_error: bool,
    pub called_stop: bool,
    pub steps: u32,
    /// Geodesic distance from the final position to the success region.
    pub distance_to_goal: f64,
    pub vlm_queries: u32,
    pub vlm_errors: u32,
    pub oscillating_steps: u32,
    /// Whether target pixels were ever in a frame; `None` when the env does not say.
    pub saw_target: Option<bool>,
    /// For a stop: whether the box the agent last pursued showed the target (the env's
    /// semantics of that frame); `None` when unknown.
    pub approached_target: Option<bool>,
    /// The stop came from exploration running out (no frontier left), not an approach.
    pub exploration_exhausted: bool,
}

/// The cause of a failed episode (docs/metrics.md); `None` for a success.
pub fn classify(e: &Evidence) -> Option<FailureCause> {
    if e.success {
        return None;
    }
    Some(if e.env_error {
        FailureCause::EnvError
    } else if e.vlm_errors > 0 && 2 * e.vlm_errors >= e.vlm_queries {
        FailureCause::VlmErrors
    } else if e.called_stop {
        // An unknown distance (NaN: an env that did not report it) is not "near".
        if e.exploration_exhausted {
            FailureCause::ExplorationExhausted
        } else if e.distance_to_goal <= NEAR_TARGET_M {
            FailureCause::StoppedNearTarget
        } else if e.approached_target == Some(true) {
            FailureCause::ApproachStoppedShort
        } else {
            FailureCause::FalsePositiveStop
        }
    } else if e.steps > 0 && 2 * e.oscillating_steps >= e.steps {
        FailureCause::OscillationTimeout
    } else {
        match e.saw_target {
            Some(true) => FailureCause::TimeoutAfterSeeingTarget,
            Some(false) => FailureCause::TimeoutNeverSawTarget,
            None => FailureCause::Timeout,
        }
    })
}

/// Failure causes counted over some episodes: each cause's count (causes in rule order,
/// those with none left out), the failures, and the failures that never saw the target.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Breakdown {
    pub episodes: usize,
    pub failures: usize,
    pub causes: Vec<(FailureCause, usize)>,
    /// Failed episodes whose env reports the target never in view (any cause).
    pub never_saw_target: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> Evidence {
        Evidence {
            success: false,
            env_error: false,
            called_stop: false,
            steps: 500,
            distance_to_goal: 4.0,
            vlm_queries: 20,
            vlm_errors: 0,
            oscillating_steps: 10,
            saw_target: Some(true),
            approached_target: None,
            exploration_exhausted: false,
        }
    }

    #[test]
    fn each_rule_names_its_cause_and_the_first_rule_that_holds_wins() {
        assert_eq!(classify(&Evidence { success: true, ..base() }), None);
        assert_eq!(classify(&Evidence { env_error: true, called_stop: true, ..base() }), Some(FailureCause::EnvError));
        assert_eq!(classify(&Evidence { vlm_errors: 10, called_stop: true, ..base() }), Some(FailureCause::VlmErrors));
        assert_eq!(classify(&Evidence { vlm_errors: 9, called_stop: true, ..base() }), Some(FailureCause::FalsePositiveStop));
        assert_eq!(classify(&Evidence { called_stop: true, distance_to_goal: 1.0, ..base() }), Some(FailureCause::StoppedNearTarget));
        // A wrong stop far from the goal whose box showed the target: the approach stopped
        // short (the reference env: 2.9 m from the sofa it approached, was false_positive_stop).
        let far = Evidence { called_stop: true, distance_to_goal: 2.9, ..base() };
        assert_eq!(classify(&Evidence { approached_target: Some(true), ..far }), Some(FailureCause::ApproachStoppedShort));
        assert_eq!(classify(&Evidence { approached_target: Some(false), ..far }), Some(FailureCause::FalsePositiveStop));
        assert_eq!(
            classify(&Evidence { approached_target: Some(true), distance_to_goal: 0.5, ..far }),
            Some(FailureCause::StoppedNearTarget)
        );
        assert_eq!(classify(&Evidence { called_stop: true, distance_to_goal: f64::NAN, ..base() }), Some(FailureCause::FalsePositiveStop));
        assert_eq!(classify(&Evidence { oscillating_steps: 250, ..base() }), Some(FailureCause::OscillationTimeout));
        assert_eq!(classify(&Evidence { oscillating_steps: 249, ..base() }), Some(FailureCause::TimeoutAfterSeeingTarget));
        assert_eq!(classify(&Evidence { saw_target: Some(false), ..base() }), Some(FailureCause::TimeoutNeverSawTarget));
        assert_eq!(classify(&Evidence { saw_target: None, ..base() }), Some(FailureCause::Timeout));
        // No VLM query at all is not "most queries failed".
        assert_eq!(classify(&Evidence { vlm_queries: 0, ..base() }), Some(FailureCause::TimeoutAfterSeeingTarget));
    }

    #[test]
    fn causes_serialize_as_their_names() {
        for c in FailureCause::ALL {
            assert_eq!(serde_json::to_value(c).unwrap(), serde_json::Value::from(c.as_str()));
        }
    }
}
