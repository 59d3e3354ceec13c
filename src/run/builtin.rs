//! Conveniences over the builtin simulated world: it as an episode set's [`World`], one
//! episode run or recorded in it, and it served over the environment protocol. Its
//! constructor is [`crate::run::builtin_world::builtin_env`].

use crate::core::prompt::Prompts;
use crate::eval::config::RunConfig;
use crate::eval::episodes::EpisodeSpec;
use crate::eval::results::EpisodeResult;
use crate::run::builtin_world::builtin_env;
use crate::run::oracle_set::OracleSet;
use crate::run::record::{record_episode, Recorded};
use crate::run::set::{run_one, World};
use crate::run::RunContext;
use crate::run::{Artifacts, RunError};
use crate::sim::{BuiltinEnv, Scene};
use std::path::Path;
use std::sync::Arc;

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
    run_one(&Builtin, RunContext::new(cfg, prompts), spec, None)
}

/// Records one builtin episode into the trace file `path` (a configuration built in code:
/// the trace names no options, and replays as recorded).
pub fn record_builtin(cfg: &RunConfig, prompts: &Arc<Prompts>, spec: &EpisodeSpec, path: &Path) -> Result<Recorded, RunError> {
    let mut o = OracleSet::new(cfg, &spec.id)?;
    let (env, _) = builtin_env(cfg, spec);
    record_episode(RunContext::new(cfg, prompts), spec, env, o.borrow(cfg), path, None)
}

/// The builtin world served over the environment protocol (`histnav sim-server`): the
/// episodes of `set`, each opened with `cfg`'s camera, odometry noise, seed and step limit.
pub struct ServedBuiltin {
    pub cfg: RunConfig,
    pub set: crate::eval::episodes::EpisodeSet,
}

impl crate::protocol::serve::Served for ServedBuiltin {
    fn hello(&self) -> crate::protocol::Hello {
        use crate::task::action::{Action, FORWARD_STEP_M, TURN_DEG};
        crate::protocol::Hello {
            protocol: crate::protocol::PROTOCOL_VERSION,
            name: "histnav-builtin (simulated)".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            camera: self.cfg.camera,
            depth_units: "metres".into(),
            actions: vec![Action::MoveForward, Action::TurnLeft, Action::TurnRight, Action::Stop],
            forward_step_m: FORWARD_STEP_M,
            turn_deg: TURN_DEG,
            success_distance_m: crate::sim::scene::SUCCESS_RADIUS,
            obstacle_band_m: None,
            // `serve` says it for itself: it is the loop that writes shared frames.
            shared_frames: false,
        }
    }
    fn episodes(&self) -> Vec<crate::protocol::EpisodeInfo> {
        self.set
            .episodes
            .iter()
            .map(|e| {
                let mut extra = std::collections::BTreeMap::new();
                extra.insert("scene_seed".to_string(), e.scene_seed.to_string());
                if let Some(m) = e.misplaced {
                    extra.insert("misplaced".to_string(), m.to_string());
                }
                crate::protocol::EpisodeInfo {
                    id: e.id.clone(),
                    target: e.target,
                    start: crate::protocol::PoseMsg { x: e.start.x, y: e.start.y, yaw: e.start.yaw },
                    geodesic_distance: e.geodesic_distance,
                    extra,
                }
            })
            .collect()
    }
    fn open(&mut self, episode_id: &str) -> Result<Box<dyn crate::oracle::env::Env>, crate::protocol::serve::NoSuchEpisode> {
        let spec = self
            .set
            .episodes
            .iter()
            .find(|e| e.id == episode_id)
            .ok_or_else(|| crate::protocol::serve::NoSuchEpisode { id: episode_id.into(), set: self.set.source.clone() })?;
        Ok(Box::new(builtin_env(&self.cfg, spec).0))
    }
    fn max_steps(&self) -> u32 {
        self.cfg.max_steps
    }
}
