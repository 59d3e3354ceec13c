//! Running episodes: the loop that connects an environment, the oracles and the agent,
//! and the parallel runner over an episode set.
//!
//! Parallelism is across episodes only (rayon); results are collected in episode order,
//! so the output does not depend on the thread count (DESIGN.md §2). Per-episode seeds are
//! derived from the run seed and the episode id, never from the order of execution.

use crate::core::agent::{Agent, AgentConfig, AgentError, Policy, StepRecord};
use crate::eval::episodes::{EpisodeSet, EpisodeSpec};
use crate::eval::metrics::{summarize, EpisodeMetrics, Summary};
use crate::math::Pose2;
use crate::oracle::detector::{Detector, SimDetectorConfig, SimulatedDetector};
use crate::oracle::env::{CameraSpec, Env, EnvError};
use crate::oracle::pointnav::PointNavPolicy;
use crate::oracle::segmenter::{Segmenter, SimulatedSegmenter};
use crate::oracle::vlm::http::{HttpVlm, HttpVlmConfig, InFlight};
use crate::oracle::vlm::parse::ParseStatus;
use crate::oracle::vlm::prompt::Prompts;
use crate::oracle::vlm::sim::{SimVlmConfig, SimulatedVlm};
use crate::oracle::vlm::Vlm;
use crate::oracle::{OracleError, Oracles};
use crate::sim::{BuiltinEnv, OdometryNoise, Scene};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;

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
            sim: "builtin (simulated)".into(),
            camera,
            agent: AgentConfig { policy, ..Default::default() },
            vlm: VlmSpec::Simulated(SimVlmConfig::default()),
            detector: SimDetectorConfig::default(),
            detector_model: None,
            segmenter_boundary_flip: 0.25,
            segmenter_model: None,
            pointnav_model: None,
            odometry_noise: OdometryNoise::default(),
            max_steps: crate::task::action::MAX_STEPS,
            seed,
            prompt_sha256: sha,
        }
    }
}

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
    pub final_hash: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunResults {
    pub summary: Summary,
    pub episodes: Vec<EpisodeResult>,
    pub config: RunConfig,
    pub episode_set: String,
}

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("episode {id}: {source}")]
    Agent { id: String, source: AgentError },
    #[error("episode {id}: {source}")]
    Env { id: String, source: EnvError },
    #[error("episode {id}: cannot write its picture: {message}")]
    Render { id: String, message: String },
    #[error("{0}")]
    Diverged(Box<crate::trace::Divergence>),
    #[error(transparent)]
    Trace(#[from] crate::trace::TraceError),
}

impl RunError {
    /// The divergence behind this error, however deep it is wrapped.
    pub fn divergence(&self) -> Option<&crate::trace::Divergence> {
        use crate::oracle::vlm::VlmError;
        use crate::oracle::OracleError;
        match self {
            RunError::Diverged(d) => Some(d),
            RunError::Env { source: EnvError::Divergence(d), .. } => Some(d),
            RunError::Agent { source: AgentError::Oracle { source, .. }, .. } => match source {
                OracleError::Divergence(d) | OracleError::Vlm(VlmError::Divergence(d)) => Some(d),
                _ => None,
            },
            _ => None,
        }
    }
}

/// What an episode leaves behind besides its result: for pictures.
pub struct Artifacts {
    pub true_path: Vec<Pose2>,
    pub agent: Agent,
    pub scene: Arc<Scene>,
    pub start: Pose2,
}

/// The seed of one seeded component of an episode, derived from the run seed and the
/// episode id (never from execution order).
pub fn component_seed(cfg: &RunConfig, episode_id: &str, label: &str) -> u64 {
    use rand::RngCore;
    crate::math::derived_rng(cfg.seed, &format!("{episode_id}/{label}")).next_u64()
}

/// Every HTTP VLM client of this process shares one in-flight limit.
fn in_flight() -> Arc<InFlight> {
    static SHARED: std::sync::OnceLock<Arc<InFlight>> = std::sync::OnceLock::new();
    Arc::clone(SHARED.get_or_init(|| Arc::new(InFlight::default())))
}

/// The oracles of an episode, as configured: the VLM (simulated or HTTP), the detector
/// and segmenter (simulated or ONNX), and the learned PointNav policy when there is one.
pub struct SimOracles {
    pub vlm: Box<dyn Vlm>,
    pub detector: Box<dyn Detector>,
    pub segmenter: Box<dyn Segmenter>,
    pub pointnav: Option<Box<dyn PointNavPolicy>>,
}

impl SimOracles {
    pub fn new(cfg: &RunConfig, episode_id: &str) -> Result<Self, RunError> {
        let seed = |label: &str| component_seed(cfg, episode_id, label);
        let fail = |e: OracleError| RunError::Agent { id: episode_id.into(), source: AgentError::Oracle { step: 0, source: e } };
        let vlm: Box<dyn Vlm> = match &cfg.vlm {
            VlmSpec::Simulated(vcfg) => Box::new(SimulatedVlm::new(SimVlmConfig { seed: seed("vlm"), ..*vcfg })),
            VlmSpec::Http(h) => {
                let key = std::env::var(crate::oracle::vlm::http::API_KEY_ENV).ok().filter(|k| !k.is_empty());
                Box::new(HttpVlm::new(h.clone(), key, seed("vlm-retry"), in_flight()).map_err(|e| fail(e.into()))?)
            }
        };
        let detector: Box<dyn Detector> = match &cfg.detector_model {
            None => Box::new(SimulatedDetector { cfg: SimDetectorConfig { seed: seed("detector"), ..cfg.detector } }),
            Some(path) => Box::new(crate::oracle::onnx::OnnxDetector::load(Path::new(path)).map_err(fail)?),
        };
        let segmenter: Box<dyn Segmenter> = match &cfg.segmenter_model {
            None => Box::new(SimulatedSegmenter { boundary_flip: cfg.segmenter_boundary_flip, seed: seed("segmenter") }),
            Some([enc, dec]) => Box::new(crate::oracle::onnx::OnnxSegmenter::load(Path::new(enc), Path::new(dec)).map_err(fail)?),
        };
        let pointnav: Option<Box<dyn PointNavPolicy>> = match &cfg.pointnav_model {
            None => None,
            Some(path) => Some(Box::new(crate::oracle::onnx::OnnxPointNav::load(Path::new(path)).map_err(fail)?)),
        };
        Ok(SimOracles { vlm, detector, segmenter, pointnav })
    }

    /// The oracles as one agent borrows them (no VLM for a policy that uses none).
    pub fn borrow(&mut self, cfg: &RunConfig) -> Oracles<'_> {
        Oracles {
            vlm: if cfg.agent.policy.uses_vlm() { Some(self.vlm.as_mut()) } else { None },
            detector: self.detector.as_mut(),
            segmenter: self.segmenter.as_mut(),
            pointnav: self.pointnav.as_deref_mut().map(|p| p as &mut dyn PointNavPolicy),
        }
    }
}

/// Builds the builtin environment of an episode.
pub fn builtin_env(cfg: &RunConfig, spec: &EpisodeSpec) -> (BuiltinEnv, Arc<Scene>) {
    let scene = Arc::new(Scene::generate(spec.scene_seed));
    let field = Arc::new(scene.goal_field(spec.target));
    let mut env = BuiltinEnv::new(
        scene.clone(),
        field,
        cfg.camera,
        spec.target,
        spec.start,
        cfg.odometry_noise,
        crate::math::mix64(cfg.seed ^ spec.scene_seed),
    );
    env.max_steps = cfg.max_steps;
    (env, scene)
}

/// Runs one episode through any environment and oracles; `on_step` sees every record.
#[allow(clippy::too_many_arguments)]
pub fn drive(
    cfg: &RunConfig,
    prompts: &Arc<Prompts>,
    spec: &EpisodeSpec,
    env: &mut dyn Env,
    oracles: Oracles<'_>,
    mut on_step: impl FnMut(&StepRecord, Pose2) -> Result<(), RunError>,
) -> Result<(EpisodeResult, Agent), RunError> {
    let id = spec.id.clone();
    // A request answered once in the episode is answered again from the memo, live or not.
    let mut memo = crate::oracle::memo::Memo::default();
    let mut memo_oracles = memo.wrap(oracles);
    let mut agent = Agent::new(cfg.agent.clone(), spec.target, env.camera(), prompts.clone());
    let mut obs = env.reset().map_err(|source| RunError::Env { id: id.clone(), source })?;
    let (mut queries, mut parse, mut rejected, mut fallbacks, mut collisions) = (0u32, ParseCounts::default(), 0u32, 0u32, 0u32);
    loop {
        let rec = agent.step(&obs, &mut memo_oracles.oracles()).map_err(|source| RunError::Agent { id: id.clone(), source })?;
        for x in &rec.vlm {
            queries += 1;
            match x.status {
                Some(ParseStatus::Ok) => parse.ok += 1,
                Some(ParseStatus::Partial) => parse.partial += 1,
                Some(ParseStatus::Unparseable) => parse.unparseable += 1,
                None => {
                    if x.answer == Some(false) {
                        rejected += 1;
                    }
                }
            }
        }
        fallbacks += rec.fallback.is_some() as u32;
        collisions += rec.collided as u32;
        on_step(&rec, env.true_pose())?;
        obs = env.step(rec.action).map_err(|source| RunError::Env { id: id.clone(), source })?;
        if rec.action == crate::task::action::Action::Stop || obs.step >= cfg.max_steps {
            break;
        }
    }
    let [v, d, s, p] = memo.hits();
    tracing::debug!(episode = %id, vlm = v, detector = d, segmenter = s, pointnav = p, "requests answered from the episode's memo (no call)");
    let m = EpisodeMetrics::from_measures(&env.measures());
    let result = EpisodeResult {
        id,
        scene_seed: spec.scene_seed,
        target: spec.target,
        policy: cfg.agent.policy,
        success: m.success,
        spl: m.spl,
        soft_spl: m.soft_spl,
        steps: m.steps,
        path_length: m.path_length,
        distance_to_goal: m.distance_to_goal,
        geodesic_distance: m.geodesic_distance,
        called_stop: m.called_stop,
        vlm_queries: queries,
        vlm_parse: parse,
        verifications_rejected: rejected,
        fallbacks,
        collisions,
        final_hash: agent.hash_hex(),
    };
    Ok((result, agent))
}

/// One builtin episode with the simulated oracles.
pub fn run_builtin_episode(cfg: &RunConfig, prompts: &Arc<Prompts>, spec: &EpisodeSpec) -> Result<(EpisodeResult, Artifacts), RunError> {
    let (mut env, scene) = builtin_env(cfg, spec);
    let mut o = SimOracles::new(cfg, &spec.id)?;
    let mut path = vec![spec.start];
    let (result, agent) = drive(cfg, prompts, spec, &mut env, o.borrow(cfg), |_, p| {
        path.push(p);
        Ok(())
    })?;
    path.push(env.true_pose());
    Ok((result, Artifacts { true_path: path, agent, scene, start: spec.start }))
}

/// Runs a set in parallel on `threads` workers; results in episode order.
pub fn run_set(
    cfg: &RunConfig,
    prompts: &Arc<Prompts>,
    set: &EpisodeSet,
    threads: usize,
    record: Option<&std::path::Path>,
    on_done: &(dyn Fn(&EpisodeResult, Artifacts) -> Result<(), RunError> + Sync),
) -> Result<RunResults, RunError> {
    use rayon::prelude::*;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads.max(1)).build().expect("a thread pool of the requested size");
    let results: Vec<Result<EpisodeResult, RunError>> = pool.install(|| {
        set.episodes
            .par_iter()
            .map(|spec| {
                let (r, art) = match record {
                    Some(dir) => {
                        let path = dir.join(trace_file_name(&spec.id, cfg.agent.policy));
                        let (r, art, _) = crate::trace::replay::record_builtin(cfg, prompts, spec, &path, None)?;
                        (r, art)
                    }
                    None => run_builtin_episode(cfg, prompts, spec)?,
                };
                on_done(&r, art)?;
                Ok(r)
            })
            .collect()
    });
    let episodes = results.into_iter().collect::<Result<Vec<_>, _>>()?;
    let items: Vec<_> = episodes.iter().map(|e| (e.target, metrics_of(e))).collect();
    Ok(RunResults { summary: summarize(&items), episodes, config: cfg.clone(), episode_set: set.source.clone() })
}

/// The trace file of an episode: `<episode id>.<policy>.mcap`.
pub fn trace_file_name(id: &str, policy: Policy) -> String {
    format!("{id}.{policy}.mcap")
}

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
