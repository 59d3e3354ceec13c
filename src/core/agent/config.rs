//! The agent's configuration: the policy (which of the paper's mechanisms are on) and
//! every parameter of the maps, the planner, the approach and the prompts.

use crate::core::approach::ApproachConfig;
use crate::core::frontier::FrontierConfig;
use crate::core::grid::MapGeometry;
use crate::core::navigator::NavigatorConfig;
use crate::core::obstacle_map::ObstacleConfig;
use crate::core::value_map::ValueMapConfig;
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
}

impl Policy {
    pub fn as_str(self) -> &'static str {
        match self {
            Policy::Full => "full",
            Policy::NoHistory => "no-history",
            Policy::Fbe => "fbe",
        }
    }
    pub fn uses_vlm(self) -> bool {
        !matches!(self, Policy::Fbe)
    }
    pub fn uses_history(self) -> bool {
        matches!(self, Policy::Full)
    }
}

impl fmt::Display for Policy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Policy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "full" => Ok(Policy::Full),
            "no-history" => Ok(Policy::NoHistory),
            "fbe" => Ok(Policy::Fbe),
            _ => Err(format!("unknown policy `{s}` (expected full, no-history or fbe)")),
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
    /// N: actions in each prompt.
    pub history_len: usize,
    /// Turns of the initial 360° rotation (12 × 30°).
    pub init_turns: u32,
    /// Steps the agent keeps its target after a frontier flip-flop.
    pub flip_flop_commit_steps: u32,
    /// Frontier values within this of each other tie (→ the geodesic-nearer one).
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

impl Default for AgentConfig {
    fn default() -> Self {
        AgentConfig {
            policy: Policy::Full,
            map: MapGeometry::default(),
            obstacle: ObstacleConfig::default(),
            frontier: FrontierConfig::default(),
            value_map: ValueMapConfig::default(),
            navigator: NavigatorConfig::default(),
            approach: ApproachConfig::default(),
            history_len: 10,
            init_turns: 12,
            flip_flop_commit_steps: 10,
            value_tie: 0.02,
            sampling: SamplingParams::default(),
            on_vlm_error: OnVlmError::Stop,
            learned_pointnav: false,
        }
    }
}
