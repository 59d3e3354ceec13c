//! The builtin simulated world as a run constructs it: the one place a driver's caller
//! names [`BuiltinEnv`]; every driver takes any [`crate::oracle::env::Env`]. Low in `run`'s
//! order, so the recorder, the replay's review and fill, and the env check all stand on it.

use crate::eval::config::RunConfig;
use crate::eval::episodes::EpisodeSpec;
use crate::sim::{BuiltinEnv, Scene};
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
