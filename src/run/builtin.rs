//! The builtin simulated world as a run constructs it: the one place a driver's caller
//! names [`BuiltinEnv`]; every driver takes any [`crate::oracle::env::Env`].

use crate::core::prompt::Prompts;
use crate::eval::config::RunConfig;
use crate::eval::episodes::EpisodeSpec;
use crate::eval::results::EpisodeResult;
use crate::run::oracles::OracleSet;
use crate::run::record::{record_episode, Recorded};
use crate::run::set::{run_one, World};
use crate::run::{Artifacts, RunError};
use crate::sim::{BuiltinEnv, Scene};
use std::path::Path;
use std::sync::Arc;

/// Builds the builtin environment of an episode, and its house (for pictures).
pub fn builtin_env(cfg: &RunConfig, spec: &EpisodeSpec) -> (BuiltinEnv, Arc<Scene>) {
    let scene = Arc::new(spec.scene());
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

/// The builtin world as an episode set's [`World`].
pub struct Builtin;

impl World for Builtin {
    type Env = BuiltinEnv;
    fn open(&self, cfg: &RunConfig, spec: &EpisodeSpec) -> Result<(BuiltinEnv, Option<Arc<Scene>>), RunError> {
        let (env, scene) = builtin_env(cfg, spec);
        Ok((env, Some(scene)))
    }
}

/// One builtin episode with the configured oracles (simulated unless the configuration
/// names live ones).
pub fn run_builtin(cfg: &RunConfig, prompts: &Arc<Prompts>, spec: &EpisodeSpec) -> Result<(EpisodeResult, Artifacts), RunError> {
    run_one(&Builtin, cfg, None, prompts, spec, None)
}

/// Records one builtin episode into the trace file `path` (a configuration built in code:
/// the trace names no options, and replays as recorded).
pub fn record_builtin(cfg: &RunConfig, prompts: &Arc<Prompts>, spec: &EpisodeSpec, path: &Path) -> Result<Recorded, RunError> {
    let mut o = OracleSet::new(cfg, &spec.id)?;
    let (env, _) = builtin_env(cfg, spec);
    record_episode(cfg, None, prompts, spec, env, o.borrow(cfg), path, None)
}
