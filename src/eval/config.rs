//! The run configuration: everything that determines a run's results, recorded in every
//! trace's header and every results file.

use crate::core::agent::{AgentConfig, OnVlmError, Policy};
use crate::core::prompt::Prompts;
use crate::core::verify_view::VerifyImage;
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
    /// How far the simulated detector's and the simulated verifier's mistakes fall on the
    /// same instances (`--perception-correlation`, [`crate::sim::appearance`]). Absent in
    /// traces recorded before it existed, whose oracles erred independently: 0.
    #[serde(default)]
    pub perception_correlation: f64,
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
        sha.insert("similarity".to_string(), prompts.similarity.sha256.clone());
        RunConfig {
            sim: BUILTIN_SIM.into(),
            camera,
            agent: AgentConfig::for_policy(policy),
            vlm: VlmSpec::Simulated(SimVlmConfig::default()),
            detector: SimDetectorConfig::default(),
            detector_model: None,
            segmenter_boundary_flip: 0.25,
            segmenter_model: None,
            pointnav_model: None,
            odometry_noise: OdometryNoise::default(),
            perception_correlation: crate::sim::appearance::DEFAULT_PERCEPTION_CORRELATION,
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

/// The options a run was given explicitly (`histnav run --lambda 0.25 …`), as opposed to
/// those left at their defaults. Recorded in every trace beside the resolved
/// [`RunConfig`], so a replay can rebuild the configuration the same command gives with
/// today's code: the explicit options over today's defaults ([`RunOptions::config`]).
/// Every default lives in the library; the CLI shows and takes them from here.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RunOptions {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resolution: Option<[u32; 2]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_steps: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub map_size: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lambda: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sector_radius: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sector_width: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub history_len: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub odometry_noise: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vlm_temperature: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vlm_max_tokens: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vlm_malformed_rate: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub on_vlm_error: Option<OnVlmError>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vlm_skill: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub verify_image: Option<VerifyImage>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub perception_correlation: Option<f64>,
    /// The ablation switches (`--prompt-history`, `--paper-fallback`, `--flip-flop`), over
    /// the policy's preset; ignored by policies without them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prompt_history: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paper_fallback: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flip_flop: Option<bool>,
    /// `--vlm URL` and the server options with it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vlm: Option<HttpVlmConfig>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detector_model: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub segmenter_model: Option<[String; 2]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pointnav_model: Option<String>,
    /// `--sim exec:…`: the env's name, version and command, and its camera.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sim: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<CameraSpec>,
    /// The obstacle band an env asks for (its hello's `obstacle_band_m`), metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub obstacle_band_m: Option<[f64; 2]>,
    /// `--prompts DIR`: the templates are read from it again when a replay rebuilds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prompts_dir: Option<String>,
}

/// An option outside the range where it means something: which option (by its command-line
/// name) and what it must be.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("--{option} must be {must}")]
pub struct OutOfRange {
    pub option: &'static str,
    pub must: String,
}

impl RunOptions {
    /// Every option given lies within its range (written so that NaN lies in none): the
    /// first one that does not, named.
    pub fn check(&self) -> Result<(), OutOfRange> {
        fn within<T: PartialOrd>(v: Option<T>, ok: impl Fn(&T) -> bool, option: &'static str, must: &str) -> Result<(), OutOfRange> {
            match v {
                Some(v) if !ok(&v) => Err(OutOfRange { option, must: must.to_string() }),
                _ => Ok(()),
            }
        }
        if let Some(t) = self.vlm_temperature.filter(|t| !(t.is_finite() && *t >= 0.0)) {
            return Err(OutOfRange { option: "vlm-temperature", must: format!("a finite number ≥ 0, not {t}") });
        }
        within(self.vlm_malformed_rate, |v| (0.0..=1.0).contains(v), "vlm-malformed-rate", "within [0, 1]")?;
        within(
            self.vlm_skill,
            |v| (0.0..=1.0).contains(v),
            "vlm-skill",
            "within [0, 1] (1: the simulated VLM's full skill, 0: uninformative scores)",
        )?;
        within(
            self.perception_correlation,
            |v| (0.0..=1.0).contains(v),
            "perception-correlation",
            "within [0, 1] (0: the simulated detector's and verifier's mistakes independent, 1: on the same instances)",
        )?;
        within(self.map_size, |v| (100..=4000).contains(v), "map-size", "100–4000 cells")?;
        within(self.max_steps, |v| (1..=100_000).contains(v), "max-steps", "1–100000")?;
        within(self.lambda, |v| (0.0..=10.0).contains(v), "lambda", "0–10")?;
        within(self.sector_radius, |v| *v > 0.0 && *v <= 10.0, "sector-radius", "within (0, 10] m")?;
        within(self.sector_width, |v| *v > 0.0 && *v <= 180.0, "sector-width", "within (0, 180]°")?;
        within(self.history_len, |v| (1..=100).contains(v), "history-len", "1–100")?;
        within(self.odometry_noise, |v| (0.0..=1.0).contains(v), "odometry-noise", "within [0, 1] metres")?;
        Ok(())
    }

    /// The configuration these options give for `policy` with today's defaults.
    pub fn config(&self, policy: Policy, prompts: &Prompts) -> RunConfig {
        let camera = match self.resolution {
            Some([w, h]) => CameraSpec::with_resolution(w, h),
            None => CameraSpec::default(),
        };
        let mut cfg = RunConfig::new(policy, self.camera.unwrap_or(camera), prompts, self.seed.unwrap_or(0));
        if let Some(sim) = &self.sim {
            cfg.sim = sim.clone();
        }
        let a = &mut cfg.agent;
        if let Some([lo, hi]) = self.obstacle_band_m {
            a.obstacle.min_obstacle_height = lo;
            a.obstacle.max_obstacle_height = hi;
        }
        if let Some(v) = self.map_size {
            a.map.size = v;
        }
        if let Some(v) = self.lambda {
            a.value_map.lambda = v;
        }
        if let Some(v) = self.sector_radius {
            a.value_map.sector_radius_m = v;
        }
        if let Some(v) = self.sector_width {
            a.value_map.sector_width_deg = v;
        }
        if let Some(v) = self.history_len {
            a.history_len = v;
        }
        if let Some(v) = self.vlm_temperature {
            a.sampling.temperature = v;
        }
        if let Some(v) = self.vlm_max_tokens {
            a.sampling.max_tokens = v;
        }
        if let Some(v) = self.on_vlm_error {
            a.on_vlm_error = v;
        }
        if let Some(v) = self.verify_image {
            a.verify_image = v;
        }
        if policy.has_switches() {
            let mut m = policy.mechanisms();
            m.prompt_history = self.prompt_history.unwrap_or(m.prompt_history);
            m.paper_fallback = self.paper_fallback.unwrap_or(m.paper_fallback);
            m.flip_flop = self.flip_flop.unwrap_or(m.flip_flop);
            a.mechanisms = Some(m);
        }
        a.learned_pointnav = self.pointnav_model.is_some();
        if let Some(v) = self.max_steps {
            cfg.max_steps = v;
        }
        if let Some(v) = self.perception_correlation {
            cfg.perception_correlation = v;
        }
        if let Some(v) = self.odometry_noise {
            cfg.odometry_noise = OdometryNoise { xy_m: v, yaw_rad: v / 10.0 };
        }
        match (&self.vlm, &mut cfg.vlm) {
            (Some(h), vlm) => *vlm = VlmSpec::Http(h.clone()),
            (None, VlmSpec::Simulated(v)) => {
                if let Some(rate) = self.vlm_malformed_rate {
                    v.malformed_rate = rate;
                }
                if let Some(skill) = self.vlm_skill {
                    v.skill = skill;
                }
            }
            (None, VlmSpec::Http(_)) => {}
        }
        cfg.detector_model = self.detector_model.clone();
        cfg.segmenter_model = self.segmenter_model.clone();
        cfg.pointnav_model = self.pointnav_model.clone();
        cfg
    }
}
