//! `histnav run`: runs an episode set with one or more policies, prints the results table,
//! writes results JSON, traces (`--record`) and pictures. The arguments become a
//! [`RunRequest`]; the library checks, prepares and runs it; this file shows progress and
//! prints.

mod args;

use super::args::onnx_models;
use super::{CliError, CliResult};
pub use args::RunArgs;
use args::{explicit_options, EnvFramesArg, Models, OnEnvErrorArg, OnnxProviderArg};
use clap::ArgMatches;
use histnav::core::agent::Policy;
use histnav::eval::results::EpisodeResult;
use histnav::eval::table::results_table;
use histnav::oracle::onnx::{OnnxOptions, Provider};
use histnav::request::{Caps, Progress, RequestError, RunRequest, Sim, Start};
use histnav::run::exec::ExecSpec;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The request these arguments make: the world, the episodes, the options given, the
/// outputs. Parsing only; the library checks the values.
fn request(a: RunArgs, m: &ArgMatches) -> Result<RunRequest, CliError> {
    let sim = match a.sim.as_str() {
        "builtin" => Sim::Builtin,
        s if s.starts_with("exec:") => {
            if !(a.env_timeout_s > 0.0 && a.env_timeout_s <= 86_400.0) {
                return Err(CliError::usage(anyhow::anyhow!("--env-timeout-s must be within (0, 86400]")));
            }
            let mut spec = ExecSpec::parse(&s[5..], std::time::Duration::from_secs_f64(a.env_timeout_s))
                .map_err(|e| CliError::usage(anyhow::anyhow!("--sim {s}: {e}")))?;
            spec.shared_frames = a.env_frames == EnvFramesArg::Shared;
            Sim::Exec { spec, skip_failed_episodes: a.on_env_error == OnEnvErrorArg::Skip }
        }
        s => {
            return Err(CliError::usage(anyhow::anyhow!(
                "unknown --sim `{s}`: give `builtin` (the simulated houses) or exec:\"CMD ARGS\" (an env speaking docs/env-protocol.md)"
            )))
        }
    };
    let http = a.server.http()?;
    if http.is_none() && a.server.vlm_model.is_some() {
        return Err(CliError::usage(anyhow::anyhow!(
            "--vlm-model names the model a live server serves; it needs --vlm URL (the simulated VLM has no model to name)"
        )));
    }
    let models = Models {
        detector: onnx_models("--detector", &a.detector, "sim", 1)?.map(|mut p| p.remove(0)),
        segmenter: onnx_models("--segmenter", &a.segmenter, "sim", 2)?.map(|p| [p[0].clone(), p[1].clone()]),
        pointnav: onnx_models("--pointnav", &a.pointnav, "geometric", 1)?.map(|mut p| p.remove(0)),
    };
    let options = explicit_options(&a, m, http, models);
    let onnx = OnnxOptions {
        intra_threads: a.onnx_threads,
        provider: match a.onnx_provider {
            OnnxProviderArg::Cpu => Provider::Cpu,
            OnnxProviderArg::Cuda => Provider::Cuda,
        },
    };
    let caps = Caps {
        episode_file_bytes: a.max_episode_file_bytes.0,
        env_listing_bytes: a.max_env_listing_bytes.0,
        journal_bytes: a.max_journal_bytes.0,
        template_bytes: a.max_template_bytes.0,
    };
    Ok(RunRequest {
        sim,
        episodes: a.episodes,
        shard: a.shard,
        policies: a.policy,
        options,
        prompts: a.prompts,
        onnx,
        out: a.out,
        record: a.record,
        force: a.force,
        resume: a.resume,
        render: a.render,
        threads: a.threads,
        caps,
        warn_unparseable_percent: a.warn_unparseable,
    })
}

pub fn main(a: RunArgs, m: &ArgMatches) -> CliResult {
    let req = request(a, m)?;
    let bad = |e: RequestError| if e.is_bad_request() { CliError::usage(e) } else { CliError::failure(e) };
    let (prepared, notices) = req.prepare().map_err(bad)?;
    for n in notices {
        eprintln!("{n}");
    }
    let finished = match prepared.run(&Bars::new()) {
        Ok(f) => f,
        Err(RequestError::Stopped { policy, done, total, journal }) => {
            let kept = journal.map(|j| format!(", journaled in {}", j.display())).unwrap_or_default();
            eprintln!("stopped: {policy}: {done} of {total} episodes finished{kept}; run the same command with --resume to finish");
            return Err(CliError::quiet(130));
        }
        Err(e) => return Err(bad(e)),
    };
    print!("{}", results_table(&finished.runs.iter().map(|(r, _)| r).collect::<Vec<_>>()));
    // Skipped VLM failures and unparseable replies change what the rates measure: say so.
    for w in finished.warnings() {
        eprintln!("{w}");
    }
    for path in finished.write().map_err(bad)? {
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}

/// A progress bar per policy on a terminal; a plain line every tenth of the set in a
/// batch job's log.
struct Bars {
    bar: std::sync::Mutex<Option<indicatif::ProgressBar>>,
    terminal: bool,
    done: AtomicUsize,
    total: AtomicUsize,
    #[allow(clippy::disallowed_types, reason = "the progress line's elapsed time: shown, never recorded")]
    started: std::sync::Mutex<Option<std::time::Instant>>,
}

impl Bars {
    fn new() -> Bars {
        Bars {
            bar: Default::default(),
            terminal: std::io::IsTerminal::is_terminal(&std::io::stderr()),
            done: AtomicUsize::new(0),
            total: AtomicUsize::new(0),
            started: Default::default(),
        }
    }
}

impl Progress for Bars {
    fn policy_started(&self, policy: Policy, total: usize, start: Start) {
        match start {
            Start::Resumed { finished } => eprintln!("{policy}: resuming, {finished} of {total} episodes finished already"),
            Start::NotStartedBefore => eprintln!("{policy}: resuming, not started before: all {total} episodes to run"),
            Start::Fresh => {}
        }
        let bar = indicatif::ProgressBar::new(total as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{prefix:>12} [{bar:30}] {pos}/{len} episodes {elapsed_precise} eta {eta} {msg}")
                .expect("a valid progress template")
                .progress_chars("=> "),
        );
        bar.set_prefix(policy.as_str());
        *self.bar.lock().expect("the bar is not poisoned") = Some(bar);
        self.done.store(0, Ordering::Relaxed);
        self.total.store(total, Ordering::Relaxed);
        #[allow(clippy::disallowed_methods, reason = "the progress line's elapsed time: shown, never recorded")]
        let now = std::time::Instant::now();
        *self.started.lock().expect("the clock is not poisoned") = Some(now);
    }

    fn episode_finished(&self, policy: Policy, r: &EpisodeResult) {
        if let Some(bar) = &*self.bar.lock().expect("the bar is not poisoned") {
            bar.inc(1);
            bar.set_message(if r.success { "last: success" } else { "last: failure" });
        }
        if !self.terminal {
            let n = self.done.fetch_add(1, Ordering::Relaxed) + 1;
            let total = self.total.load(Ordering::Relaxed);
            if n == total || n.is_multiple_of(total.div_ceil(10).max(1)) {
                let secs = self.started.lock().expect("the clock is not poisoned").map_or(0, |t| t.elapsed().as_secs());
                eprintln!("{policy}: {n}/{total} episodes ({secs} s)");
            }
        }
    }

    fn policy_ended(&self, _policy: Policy) {
        if let Some(bar) = self.bar.lock().expect("the bar is not poisoned").take() {
            bar.finish_and_clear();
        }
    }
}
