//! `histnav sim-server`: the builtin simulated world served over the environment protocol
//! on stdin/stdout (docs/env-protocol.md), for `histnav run --sim exec:"histnav sim-server"`
//! and for testing other clients. Logs go to stderr; stdout carries only messages.

use super::{CliError, CliResult};
use clap::Args;
use histnav::eval::config::RunOptions;
use histnav::eval::episodes::EpisodeSet;

#[derive(Args, Debug)]
pub struct SimServerArgs {
    /// The episodes it serves: builtin:N@SEED[,misplaced=F] or an episode JSON file.
    #[arg(long, default_value = "builtin:20@7")]
    pub episodes: String,
    /// Camera resolution WxH (HFOV 79°, camera at 0.88 m).
    #[arg(long, default_value_t = super::args::Resolution::default(), value_parser = super::args::parse_resolution)]
    pub resolution: super::args::Resolution,
    /// Seed of the odometry noise (as `run --seed`).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Odometry noise, metres per motion (as `run --odometry-noise`).
    #[arg(long, default_value_t = histnav::sim::OdometryNoise::default().xy_m)]
    pub odometry_noise: f64,
    /// The step limit it ends episodes at.
    #[arg(long, default_value_t = histnav::task::MAX_STEPS)]
    pub max_steps: u32,
    /// The largest episode file read (e.g. 64M, 512K).
    #[arg(long, default_value_t = super::ByteSize(histnav::eval::episodes::MAX_EPISODE_FILE_BYTES), value_parser = super::parse_bytes)]
    pub max_episode_file_bytes: super::ByteSize,
}

pub fn main(a: SimServerArgs) -> CliResult {
    let set = EpisodeSet::from_arg_capped(&a.episodes, a.max_episode_file_bytes.0).map_err(CliError::usage)?;
    if !(0.0..=1.0).contains(&a.odometry_noise) || a.max_steps == 0 {
        return Err(CliError::usage(anyhow::anyhow!("--odometry-noise must be within [0, 1] and --max-steps positive")));
    }
    let options = RunOptions {
        resolution: Some([a.resolution.0, a.resolution.1]),
        seed: Some(a.seed),
        odometry_noise: Some(a.odometry_noise),
        max_steps: Some(a.max_steps),
        ..Default::default()
    };
    let cfg = options.config(histnav::core::agent::Policy::Fbe, &Default::default());
    histnav::protocol::keep_large_buffers();
    let mut world = histnav::run::builtin::ServedBuiltin { cfg, set };
    let stdin = std::io::stdin().lock();
    let stdout = std::io::stdout().lock();
    histnav::protocol::serve(&mut world, stdin, stdout).map_err(CliError::failure)
}
