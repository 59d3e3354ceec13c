//! The agent's configuration: the policy (which of the paper's mechanisms are on) and
//! every parameter of the maps, the planner, the approach and the prompts.

use crate::core::approach::ApproachConfig;
use crate::core::frontier::FrontierConfig;
use crate::core::grid::MapGeometry;
use crate::core::navigator::NavigatorConfig;
use crate::core::obstacle_map::ObstacleConfig;
use crate::core::value_map::ValueMapConfig;
use crate::core::verify_view::VerifyImage;
use crate::oracle::vlm::SamplingParams;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Policy {
    Full,
    NoHistory,
    Fbe,
    /// VLFM's policy (Yokoyama et al., ICRA 2024) in our world: one target-similarity
    /// score per frame on the forward cone with VLFM's confidence, its fusion and frontier
    /// value; detections, unverified, kept in VLFM's object point cloud and approached at
    /// its nearest point (`core::object_cloud`).
    Vlfm,
}

impl Policy {
    pub fn as_str(self) -> &'static str {
        match self {
            Policy::Full => "full",
            Policy::NoHistory => "no-history",
            Policy::Fbe => "fbe",
            Policy::Vlfm => "vlfm",
        }
    }
    pub fn uses_vlm(self) -> bool {
        !matches!(self, Policy::Fbe)
    }
    /// The prompt templates this policy renders (by name): a change to another template
    /// cannot change what it does.
    pub fn templates(self) -> &'static [&'static str] {
        match self {
            Policy::Full | Policy::NoHistory => &["action_scores", "verify"],
            Policy::Vlfm => &["similarity"],
            Policy::Fbe => &[],
        }
    }
    /// Whether a detection is verified by the VLM before it is approached (the paper's
    /// §II-D); `fbe` and `vlfm` approach what the detector reports.
    pub fn verifies(self) -> bool {
        matches!(self, Policy::Full | Policy::NoHistory)
    }
    /// The preset's mechanisms. `full` is the paper: the action history in the prompt and
    /// the paper's oscillation fallback (§II-C); the flip-flop commitment is ours, not the
    /// paper's, and is off unless asked for (`--flip-flop on`). `no-history` is the paper's
    /// ablation "w/o action history": no history in the prompt and no fallback. `fbe` has
    /// neither (it asks no VLM).
    pub fn mechanisms(self) -> Mechanisms {
        match self {
            Policy::Full => Mechanisms { prompt_history: true, paper_fallback: true, flip_flop: false },
            Policy::NoHistory | Policy::Fbe | Policy::Vlfm => Mechanisms { prompt_history: false, paper_fallback: false, flip_flop: false },
        }
    }
    /// What a configuration recorded before the switches existed meant (its trace has no
    /// `mechanisms`): `full` had all three on, the others none.
    fn legacy_mechanisms(self) -> Mechanisms {
        let on = matches!(self, Policy::Full);
        Mechanisms { prompt_history: on, paper_fallback: on, flip_flop: on }
    }
    /// Whether the component switches (`--prompt-history`, `--paper-fallback`,
    /// `--flip-flop`) mean anything for this policy: only for the VLM-prompting ones.
    pub fn has_switches(self) -> bool {
        matches!(self, Policy::Full | Policy::NoHistory)
    }
}

/// The component switches an ablation turns on and off one by one, each recorded in the
/// configuration (and so in every trace header and results file).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Mechanisms {
    /// The last N actions and the paper's two instructions in the action-score prompt.
    pub prompt_history: bool,
    /// The paper's fallback (§II-C): on a persistent oscillation of the actions, repeat the
    /// last valid non-turn action.
    pub paper_fallback: bool,
    /// Ours, not the paper's: when the exploration target alternates between two
    /// frontiers (A, B, A, B), keep the current one for `flip_flop_commit_steps` and
    /// apply the same fallback.
    pub flip_flop: bool,
}

impl Mechanisms {
    /// `+flip-flop`, `-fallback` … : how these differ from `policy`'s preset ("" when not).
    pub fn suffix(self, policy: Policy) -> String {
        let p = policy.mechanisms();
        let mut out = String::new();
        for (name, on, preset) in [
            ("prompt-history", self.prompt_history, p.prompt_history),
            ("fallback", self.paper_fallback, p.paper_fallback),
            ("flip-flop", self.flip_flop, p.flip_flop),
        ] {
            if on != preset {
                out.push(if on { '+' } else { '-' });
                out.push_str(name);
            }
        }
        out
    }
}

impl fmt::Display for Policy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A policy name histnav does not know.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown policy `{0}` (expected full, no-history, fbe or vlfm)")]
pub struct UnknownPolicy(pub String);

impl FromStr for Policy {
    type Err = UnknownPolicy;
    fn from_str(s: &str) -> Result<Self, UnknownPolicy> {
        match s {
            "full" => Ok(Policy::Full),
            "no-history" => Ok(Policy::NoHistory),
            "fbe" => Ok(Policy::Fbe),
            "vlfm" => Ok(Policy::Vlfm),
            _ => Err(UnknownPolicy(s.into())),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentConfig {
    pub policy: Policy,
    pub map: MapGeometry,
    pub obstacle: ObstacleConfig,
    pub frontier: FrontierConfig,
    pub value_map: ValueMapConfig,
    pub navigator: NavigatorConfig,
    pub approach: ApproachConfig,
    /// The component switches; `None` only in configurations recorded before they
    /// existed (read through [`AgentConfig::mechanisms`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mechanisms: Option<Mechanisms>,
    /// N: actions in each prompt.
    pub history_len: usize,
    /// What a verification request shows (`--verify-image`; absent in older configs:
    /// boxed).
    #[serde(default, skip_serializing_if = "VerifyImage::is_boxed")]
    pub verify_image: VerifyImage,
    /// Turns of the initial 360° rotation (12 × 30°).
    pub init_turns: u32,
    /// Steps the agent keeps its target after a frontier flip-flop.
    pub flip_flop_commit_steps: u32,
    /// Frontier values within this of each other tie (→ the geodesic-nearer one); not for
    /// `vlfm`, which takes the highest value as VLFM does.
    pub value_tie: f32,
    pub sampling: SamplingParams,
    /// What a failed VLM call does: stop the episode (default) or skip that query.
    #[serde(default, skip_serializing_if = "OnVlmError::is_stop")]
    pub on_vlm_error: OnVlmError,
    /// Navigate with the learned PointNav policy oracle (`--pointnav onnx:PATH`, the
    /// paper's VER) instead of the geometric navigator.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub learned_pointnav: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OnVlmError {
    #[default]
    Stop,
    Skip,
}

impl OnVlmError {
    fn is_stop(&self) -> bool {
        *self == OnVlmError::Stop
    }
}

impl AgentConfig {
    /// The configuration of `policy` with every other parameter at its default.
    pub fn for_policy(policy: Policy) -> AgentConfig {
        AgentConfig { policy, mechanisms: Some(policy.mechanisms()), ..Default::default() }
    }
    /// The mechanisms in force.
    pub fn mechanisms(&self) -> Mechanisms {
        if !self.policy.has_switches() {
            return self.policy.mechanisms();
        }
        self.mechanisms.unwrap_or_else(|| self.policy.legacy_mechanisms())
    }
    /// The policy with how its mechanisms differ from the preset: `full`, `full+flip-flop`,
    /// `full-fallback-prompt-history` …
    pub fn label(&self) -> String {
        format!("{}{}", self.policy, self.mechanisms().suffix(self.policy))
    }
}

impl Default for AgentConfig {
    fn default() -> Self {
        AgentConfig {
            policy: Policy::Full,
            mechanisms: Some(Policy::Full.mechanisms()),
            map: MapGeometry::default(),
            obstacle: ObstacleConfig::default(),
            frontier: FrontierConfig::default(),
            value_map: ValueMapConfig::default(),
            navigator: NavigatorConfig::default(),
            approach: ApproachConfig::default(),
            history_len: 10,
            verify_image: VerifyImage::Boxed,
            init_turns: 12,
            flip_flop_commit_steps: 10,
            value_tie: 0.02,
            sampling: SamplingParams::default(),
            on_vlm_error: OnVlmError::Stop,
            learned_pointnav: false,
        }
    }
}
