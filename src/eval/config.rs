//! The run configuration: everything that determines a run's results, recorded in every
//! trace's header and every results file.

use crate::core::agent::{AgentConfig, Policy};
use crate::core::prompt::Prompts;
use crate::oracle::env::CameraSpec;
use crate::oracle::vlm::http::HttpVlmConfig;
use crate::sim::oracles::{SimDetectorConfig, SimVlmConfig};
use crate::sim::OdometryNoise;
use serde::{Deserialize, Serialize};

/// The name the builtin simulated world runs under (`RunConfig::sim`).
pub const BUILTIN_SIM: &str = "builtin (simulated)";

/// Which VLM answers the prompts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum VlmSpec {
    /// The simulated VLM (not a real model).
    Simulated(SimVlmConfig),
    /// A live OpenAI-compatible server (no API key here: it comes from the environment).
    Http(HttpVlmConfig),
}

/// Everything that determines a run's results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunConfig {
    pub sim: String,
    pub camera: CameraSpec,
    pub agent: AgentConfig,
    pub vlm: VlmSpec,
    pub detector: SimDetectorConfig,
    /// `--detector onnx:PATH`: a YOLO-family ONNX export instead of the simulated detector.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detector_model: Option<String>,
    pub segmenter_boundary_flip: f64,
    /// `--segmenter onnx:ENCODER,DECODER`: a Mobile-SAM export instead of the simulated
    /// segmenter.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub segmenter_model: Option<[String; 2]>,
    /// `--pointnav onnx:PATH`: a PointNav policy export (VER); `agent.learned_pointnav`
    /// is then set.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pointnav_model: Option<String>,
    pub odometry_noise: OdometryNoise,
    pub max_steps: u32,
    pub seed: u64,
    /// sha256 of each prompt template in use.
    pub prompt_sha256: std::collections::BTreeMap<String, String>,
}

impl RunConfig {
    pub fn new(policy: Policy, camera: CameraSpec, prompts: &Prompts, seed: u64) -> Self {
        let mut sha = std::collections::BTreeMap::new();
        sha.insert("action_scores".to_string(), prompts.action_scores.sha256.clone());
        sha.insert("verify".to_string(), prompts.verify.sha256.clone());
        RunConfig {
            sim: BUILTIN_SIM.into(),
            camera,
            agent: AgentConfig { policy, ..Default::default() },
            vlm: VlmSpec::Simulated(SimVlmConfig::default()),
            detector: SimDetectorConfig::default(),
            detector_model: None,
            segmenter_boundary_flip: 0.25,
            segmenter_model: None,
            pointnav_model: None,
            odometry_noise: OdometryNoise::default(),
            max_steps: crate::task::MAX_STEPS,
            seed,
            prompt_sha256: sha,
        }
    }
}

impl RunConfig {
    /// Whether this configuration runs in the builtin simulated world.
    pub fn is_builtin(&self) -> bool {
        self.sim == BUILTIN_SIM
    }
}
