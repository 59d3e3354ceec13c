//! `histnav env check`: the conformance check of an environment (`run::env_check`) — the
//! first thing to run on a new bridge.

use super::{CliError, CliResult};
use clap::Subcommand;

#[derive(Subcommand, Debug)]
pub enum EnvCmd {
    /// Probe an environment (a full spin, a turn back, forward steps until a collision,
    /// a stop) and check that its frames, poses, actions and measures agree with each other
    /// and with docs/env-protocol.md: turns and steps of the declared size and handedness,
    /// z-depth in metres (the floor at height 0 across every column), the declared camera
    /// height, frames that move as the poses say, semantics on the RGB's edges, measures
    /// that hold together.
    ///
    /// Exit 0 when every check holds, 1 naming each failed check with its figures and the
    /// likely cause, 2 when the env cannot be probed at all.
    Check {
        /// `builtin` (the simulated houses) or exec:"CMD ARGS" (an env speaking the protocol).
        #[arg(long)]
        sim: String,
        /// The episode to probe (default: the env's first; for builtin, builtin:1@SEED's).
        #[arg(long)]
        episode: Option<String>,
        /// With builtin: the seed of the episode set builtin:1@SEED probed.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// With builtin: the camera resolution WxH (default 160x120; an exec env's camera is
        /// its own).
        #[arg(long, value_parser = super::args::parse_resolution)]
        resolution: Option<super::args::Resolution>,
        /// With exec: how long the env may take to answer one request, seconds.
        #[arg(long, default_value_t = histnav::run::exec::DEFAULT_TIMEOUT.as_secs_f64())]
        env_timeout_s: f64,
        /// The checks as JSON on stdout instead of the table.
        #[arg(long)]
        json: bool,
    },
}

pub fn main(cmd: EnvCmd) -> CliResult {
    let EnvCmd::Check { sim, episode, seed, resolution, env_timeout_s, json } = cmd;
    use histnav::run::env_check::{analyse, open_builtin, open_exec, probe, report, Verdict};
    let broken = |e: &dyn std::fmt::Display| CliError::usage(anyhow::anyhow!("--sim {sim}: {e}"));
    let (what, facts, seen) = match sim.as_str() {
        "builtin" => {
            if episode.is_some() {
                return Err(CliError::usage(anyhow::anyhow!("--episode names an exec env's episode; for builtin give --seed")));
            }
            let set = histnav::eval::episodes::generate(1, seed);
            let spec = &set.episodes[0];
            let r = resolution.unwrap_or(super::args::Resolution(160, 120));
            let (mut env, facts) = open_builtin(spec, histnav::oracle::env::CameraSpec::with_resolution(r.0, r.1));
            let p = probe(&mut env, &facts).map_err(|e| broken(&e))?;
            (format!("builtin (simulated), episode {}", spec.id), facts, p)
        }
        s if s.starts_with("exec:") => {
            if resolution.is_some() {
                return Err(CliError::usage(anyhow::anyhow!(
                    "--resolution sets the builtin world's camera; an exec env's camera is the one its hello declares"
                )));
            }
            if !(env_timeout_s > 0.0 && env_timeout_s <= 86_400.0) {
                return Err(CliError::usage(anyhow::anyhow!("--env-timeout-s must be within (0, 86400]")));
            }
            #[cfg(unix)]
            // SAFETY: setting a signal's disposition before any thread is started.
            unsafe {
                libc::signal(libc::SIGPIPE, libc::SIG_IGN);
            }
            let spec =
                histnav::run::exec::ExecSpec::parse(&s[5..], std::time::Duration::from_secs_f64(env_timeout_s)).map_err(|e| broken(&e))?;
            let (mut env, facts, id) =
                open_exec(&spec, episode.as_deref(), histnav::run::exec::MAX_LISTING_BYTES).map_err(|e| broken(&e))?;
            let name = format!("{} {}", env.hello().name, env.hello().version);
            let p = probe(&mut env, &facts).map_err(|e| broken(&e))?;
            (format!("{name} (`{}`), episode {id}", spec.display()), facts, p)
        }
        _ => return Err(CliError::usage(anyhow::anyhow!("--sim {sim}: give `builtin` or exec:\"CMD ARGS\""))),
    };
    let checks = analyse(&facts, &seen);
    let what = format!("{what}, {} steps probed", seen.seen.len() - 1);
    if json {
        let v = serde_json::json!({"env": what, "checks": checks});
        println!("{}", serde_json::to_string_pretty(&v).map_err(CliError::failure)?);
    } else {
        print!("{}", report(&what, &checks));
    }
    if checks.iter().any(|c| c.verdict == Verdict::Fail) {
        return Err(CliError::quiet(1));
    }
    Ok(())
}
