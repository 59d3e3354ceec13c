//! An evaluation as one request: what `histnav run` does, as a library call.
//!
//! Roles, and how they call each other:
//! - A [`RunRequest`] says what to run (the world, the episode set, the shard, the
//!   policies), with which options, and where its outputs go. [`RunRequest::check`]
//!   refuses what is out of range or would do nothing, naming the option.
//! - [`RunRequest::prepare`] does everything that can fail before the first episode:
//!   it applies the process-wide settings (one place: ONNX options; with an env in another
//!   process, SIGPIPE ignored and large pipe buffers kept), asks an exec env what it is,
//!   loads every ONNX model, asks a live VLM one question, checks that the outputs can be
//!   written and replace nothing they should not, resolves the episode set and the shard,
//!   and reads the prompt templates. It returns a [`PreparedRun`] and the notices a user
//!   should read (an option that does nothing, prompt edits not built in).
//! - [`PreparedRun::run`] runs each policy in turn over the set, each journaled beside its
//!   results file (so `resume` continues it), drawing a picture per episode when asked,
//!   telling a [`Progress`] as it goes; it returns [`Finished`].
//! - [`Finished::write`] writes each policy's results file — a shard's results wrapped
//!   with where they belong ([`crate::eval::results_file::ResultsFile::of_run`]) — and
//!   removes the journals, which have done their job.
//!
//! Nothing here prints: the CLI's `run` verb parses arguments into a request, shows
//! [`Progress`], prints the notices, the table and [`Finished::warnings`].

use crate::core::agent::Policy;
use crate::core::prompt::Prompts;
use crate::eval::config::{OutOfRange, RunOptions};
use crate::eval::episodes::{EpisodeError, EpisodeSet};
use crate::eval::fingerprint::RunIdentity;
use crate::eval::results::{EpisodeResult, RunResults};
use crate::eval::results_file::{ResultsFile, ResultsFileError};
use crate::eval::shard::Shard;
use crate::oracle::onnx::OnnxOptions;
use crate::oracle::vlm::VlmError;
use crate::oracle::OracleError;
use crate::protocol::messages::{EpisodeInfo, Hello};
use crate::run::error::RunError;
use crate::run::exec::{ExecError, ExecSpec, ExecWorld};
use crate::run::journal::{Journal, JournalError};
use crate::run::prompts::PromptError;
use crate::run::set::{run_set, trace_file_name, Outputs};
use crate::run::{Artifacts, RunContext};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Where the episodes run.
#[derive(Debug, Clone)]
pub enum Sim {
    /// The builtin simulated houses.
    Builtin,
    /// An env in another process, speaking the environment protocol.
    Exec {
        spec: ExecSpec,
        /// When the env fails in an episode: record it as failed with the cause and go on
        /// (true), or end the run (false).
        skip_failed_episodes: bool,
    },
}

/// The most bytes each input of a run is read up to (bounded memory whatever a file holds).
#[derive(Debug, Clone, Copy)]
pub struct Caps {
    pub episode_file_bytes: u64,
    pub env_listing_bytes: u64,
    pub journal_bytes: u64,
    pub template_bytes: u64,
}

impl Default for Caps {
    fn default() -> Self {
        Caps {
            episode_file_bytes: crate::eval::episodes::MAX_EPISODE_FILE_BYTES,
            env_listing_bytes: crate::run::exec::MAX_LISTING_BYTES,
            journal_bytes: crate::run::journal::MAX_JOURNAL_BYTES,
            template_bytes: crate::run::prompts::MAX_TEMPLATE_BYTES,
        }
    }
}

/// Everything a run is: the command line of `histnav run`, as data.
#[derive(Debug, Clone)]
pub struct RunRequest {
    pub sim: Sim,
    /// `builtin:N@SEED[,misplaced=F]`, an episode JSON file, or with an exec env `sim` /
    /// `sim:N` (its own episodes, or its first N).
    pub episodes: String,
    pub shard: Option<Shard>,
    /// Run one after another over the same episodes.
    pub policies: Vec<Policy>,
    /// The options given (not left at their defaults): they are recorded in each trace.
    pub options: RunOptions,
    /// Prompt templates from this directory instead of the built-in ones.
    pub prompts: Option<PathBuf>,
    pub onnx: OnnxOptions,
    /// The results file; with several policies, `STEM.POLICY.json` beside it.
    pub out: Option<PathBuf>,
    /// Record every episode into this directory.
    pub record: Option<PathBuf>,
    /// Replace traces of this run already in `record`.
    pub force: bool,
    /// Continue the run whose journals lie beside `out`.
    pub resume: bool,
    /// One top-down picture per episode into this directory.
    pub render: Option<PathBuf>,
    /// At most this many episodes compute at once (results do not depend on it).
    pub threads: usize,
    pub caps: Caps,
    /// [`Finished::warnings`] names a policy when more than this share (%) of its VLM
    /// replies could not be parsed.
    pub warn_unparseable_percent: f64,
}

impl RunRequest {
    /// A request with every option at its default: `policies` over `episodes` in the
    /// builtin world, nothing written.
    pub fn new(episodes: &str, policies: &[Policy]) -> RunRequest {
        RunRequest {
            sim: Sim::Builtin,
            episodes: episodes.to_string(),
            shard: None,
            policies: policies.to_vec(),
            options: RunOptions::default(),
            prompts: None,
            onnx: OnnxOptions::default(),
            out: None,
            record: None,
            force: false,
            resume: false,
            render: None,
            threads: 1,
            caps: Caps::default(),
            warn_unparseable_percent: DEFAULT_WARN_UNPARSEABLE_PERCENT,
        }
    }
}

/// The share of unparseable VLM replies (%) above which a run warns by default.
pub const DEFAULT_WARN_UNPARSEABLE_PERCENT: f64 = 20.0;

/// Why a run was refused, failed or stopped; what failed, and on which input.
#[derive(Debug, thiserror::Error)]
pub enum RequestError {
    #[error(transparent)]
    OutOfRange(#[from] OutOfRange),
    #[error("no --policy given: name at least one")]
    NoPolicy,
    #[error("--threads must be 1–{max}", max = crate::run::sched::MAX_THREADS)]
    Threads,
    #[error(
        "--prompt-history, --paper-fallback and --flip-flop switch mechanisms of the VLM-prompting policies (full, no-history); --policy {policies} has none"
    )]
    SwitchesWithoutMechanisms { policies: String },
    #[error("--vlm-skill degrades the simulated VLM; it means nothing with a live --vlm server")]
    SkillOfLiveVlm,
    #[error(
        "--perception-correlation ties the simulated detector's mistakes to the simulated VLM's; it means nothing with a live --vlm or --detector"
    )]
    CorrelationOfLiveOracle,
    #[error("--episodes {episodes} takes the episodes of an env: it needs --sim exec:\"CMD\"")]
    EnvEpisodesWithoutEnv { episodes: String },
    #[error("--episodes {episodes}: give sim or sim:N with N ≥ 1")]
    EnvEpisodes { episodes: String },
    #[error("--resume continues the run whose results go to --out: give the same --out")]
    ResumeWithoutOut,
    #[error("--resume: no journal at {} (was this run started with this --out?)", path.display())]
    NoJournal { path: PathBuf },
    #[error("--sim {sim}: {source}")]
    Env { sim: String, source: Box<ExecError> },
    #[error("--sim {sim}: the env asks for the obstacle band {lo}–{hi} m, which is not a band")]
    ObstacleBand { sim: String, lo: f64, hi: f64 },
    #[error("{option}: {source}")]
    Model { option: &'static str, source: OracleError },
    #[error("--vlm: {0}")]
    Vlm(VlmError),
    #[error(transparent)]
    Episodes(#[from] EpisodeError),
    #[error(transparent)]
    Prompts(#[from] PromptError),
    #[error("--out {} is one of the command's inputs ({}): writing it would destroy it; give another path", out.display(), input.display())]
    OutIsInput { out: PathBuf, input: PathBuf },
    #[error("--out {} is in the --record directory and named like a trace: it would overwrite a recorded episode; give another path", out.display())]
    OutIsTrace { out: PathBuf },
    #[error("{option}: directory {} does not exist", dir.display())]
    NoDirectory { option: &'static str, dir: PathBuf },
    #[error("{option}: cannot write into {}: {source}", dir.display())]
    NotWritable { option: &'static str, dir: PathBuf, source: std::io::Error },
    #[error("cannot create --render directory {}: {source}", dir.display())]
    RenderDirectory { dir: PathBuf, source: std::io::Error },
    #[error("--record {}: {count} of this run's traces are there already ({first}, …); give another directory, or --force to replace them", dir.display())]
    TracesExist { dir: PathBuf, count: usize, first: String },
    #[error(transparent)]
    Journal(#[from] JournalError),
    /// An episode failed (the agent, the env, a picture, a trace).
    #[error(transparent)]
    Run(RunError),
    /// A stop was asked for: `done` of `total` episodes of `policy` finished, journaled.
    #[error("stopped: {policy}: {done} of {total} episodes finished")]
    Stopped { policy: Policy, done: usize, total: usize, journal: Option<PathBuf> },
    #[error(transparent)]
    Write(#[from] ResultsFileError),
}

impl RequestError {
    /// The request itself is wrong (bad option, unreadable input, unusable output), as
    /// opposed to a run that failed or was stopped: the CLI's exit code 2.
    pub fn is_bad_request(&self) -> bool {
        !matches!(self, RequestError::Run(_) | RequestError::Stopped { .. } | RequestError::Write(_))
    }
}

/// How a policy starts: afresh, or resumed from its journal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Start {
    Fresh,
    /// `finished` episodes are in the journal already.
    Resumed {
        finished: usize,
    },
    /// `resume` was asked for, but this policy had not started.
    NotStartedBefore,
}

/// What a run tells as it goes (every method has a default that does nothing).
pub trait Progress: Sync {
    /// `policy` starts over `total` episodes.
    fn policy_started(&self, _policy: Policy, _total: usize, _start: Start) {}
    /// An episode finished (its picture written, when asked).
    fn episode_finished(&self, _policy: Policy, _result: &EpisodeResult) {}
    /// `policy` ended, finished or not.
    fn policy_ended(&self, _policy: Policy) {}
}

/// Says nothing.
pub struct Silent;
impl Progress for Silent {}

/// A request that passed every check before the first episode.
pub struct PreparedRun {
    request: RunRequest,
    /// The whole set, and the part of it this shard runs.
    full_set: EpisodeSet,
    set: EpisodeSet,
    prompts: Arc<Prompts>,
    /// The options recorded, with the exec env's name and camera filled in.
    options: RunOptions,
}

/// Every policy's results, in the request's order, each with the run (and shard) it
/// belongs to.
pub struct Finished {
    pub runs: Vec<(RunResults, RunIdentity)>,
    out: Option<PathBuf>,
    policies: usize,
    journals: Vec<PathBuf>,
    warn_unparseable_percent: f64,
}

impl RunRequest {
    /// The request's own values within range (nothing read, nothing started).
    pub fn check(&self) -> Result<(), RequestError> {
        if self.policies.is_empty() {
            return Err(RequestError::NoPolicy);
        }
        if !(1..=crate::run::sched::MAX_THREADS).contains(&self.threads) {
            return Err(RequestError::Threads);
        }
        if !(0.0..=100.0).contains(&self.warn_unparseable_percent) {
            return Err(OutOfRange { option: "warn-unparseable", must: "a share of replies, 0–100 %".into() }.into());
        }
        let o = &self.options;
        o.check()?;
        if o.vlm.is_some() && o.vlm_skill.is_some() {
            return Err(RequestError::SkillOfLiveVlm);
        }
        if (o.vlm.is_some() || o.detector_model.is_some()) && o.perception_correlation.is_some() {
            return Err(RequestError::CorrelationOfLiveOracle);
        }
        let switches = o.prompt_history.is_some() || o.paper_fallback.is_some() || o.flip_flop.is_some();
        if switches && !self.policies.iter().any(|p| p.has_switches()) {
            let policies = self.policies.iter().map(|p| p.as_str()).collect::<Vec<_>>().join(",");
            return Err(RequestError::SwitchesWithoutMechanisms { policies });
        }
        if !(1..=64).contains(&self.onnx.intra_threads) {
            return Err(OutOfRange { option: "onnx-threads", must: "1–64".into() }.into());
        }
        if self.resume && self.out.is_none() {
            return Err(RequestError::ResumeWithoutOut);
        }
        Ok(())
    }

    /// The results file of `policy` (one policy: `out` itself; several: `STEM.POLICY.json`).
    pub fn results_path(&self, policy: Policy) -> Option<PathBuf> {
        Some(results_path(self.out.as_ref()?, self.policies.len(), policy))
    }

    /// The journal of `policy`'s run, beside its results file.
    pub fn journal_path(&self, policy: Policy) -> Option<PathBuf> {
        self.results_path(policy).map(|p| Journal::path_for(&p))
    }

    fn sim_shown(&self) -> String {
        match &self.sim {
            Sim::Builtin => "builtin".into(),
            Sim::Exec { spec, .. } => format!("exec:{}", spec.display()),
        }
    }

    /// The settings that hold for the whole process, applied in this one place.
    fn apply_process_settings(&self) {
        crate::oracle::onnx::set_options(self.onnx);
        if let Sim::Exec { .. } = self.sim {
            // An env in another process: writing to one that has exited must be an error
            // to report, not the end of the program.
            #[cfg(unix)]
            // SAFETY: setting a signal's disposition before this run starts any thread.
            unsafe {
                libc::signal(libc::SIGPIPE, libc::SIG_IGN);
            }
            crate::protocol::keep_large_buffers();
        }
    }

    /// Everything that can fail before the first episode, checked; the run ready, and the
    /// notices to show.
    pub fn prepare(self) -> Result<(PreparedRun, Vec<String>), RequestError> {
        self.check()?;
        self.apply_process_settings();
        let mut notices = Vec::new();
        // An env in another process is asked what it is before any episode.
        let probed: Option<(Hello, Vec<EpisodeInfo>)> = match &self.sim {
            Sim::Builtin => None,
            Sim::Exec { spec, .. } => Some(
                crate::run::exec::probe(spec, self.caps.env_listing_bytes)
                    .map_err(|e| RequestError::Env { sim: self.sim_shown(), source: Box::new(e) })?,
            ),
        };
        if let Some((hello, _)) = &probed {
            let (w, h) = (hello.camera.width, hello.camera.height);
            if let Some([rw, rh]) = self.options.resolution.filter(|&r| r != [w, h]) {
                notices.push(format!(
                    "WARNING: --resolution {rw}x{rh} is not used: with --sim exec: the camera is the env's own, {w}×{h} by its hello (set it in the env's options)"
                ));
            }
            if let Some([lo, hi]) = hello.obstacle_band_m {
                if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo < hi && hi <= 5.0) {
                    return Err(RequestError::ObstacleBand { sim: self.sim_shown(), lo, hi });
                }
            }
        }
        self.load_models()?;
        self.ask_the_vlm()?;
        self.check_out()?;
        let full_set = self.episode_set(probed.as_ref())?;
        let set = match self.shard {
            Some(s) => EpisodeSet {
                source: full_set.source.clone(),
                episodes: s.positions(full_set.episodes.len()).into_iter().map(|i| full_set.episodes[i].clone()).collect(),
            },
            None => full_set.clone(),
        };
        self.check_record(&set)?;
        let prompts = Arc::new(match &self.prompts {
            Some(dir) => crate::run::prompts::load_capped(dir, self.caps.template_bytes)?,
            None => {
                notices.extend(crate::run::prompts::unbuilt_edits());
                Prompts::default()
            }
        });
        if let Some(dir) = &self.render {
            std::fs::create_dir_all(dir).map_err(|source| RequestError::RenderDirectory { dir: dir.clone(), source })?;
        }
        let mut options = self.options.clone();
        options.prompts_dir = self.prompts.as_ref().map(|d| d.display().to_string());
        if let (Sim::Exec { spec, .. }, Some((hello, _))) = (&self.sim, &probed) {
            // The env's camera is the run's; its name is the run's sim.
            options.sim = Some(format!("{} {} (exec: {})", hello.name, hello.version, spec.display()));
            options.camera = Some(hello.camera);
            options.resolution = None;
            options.obstacle_band_m = hello.obstacle_band_m;
        }
        if self.resume && !self.policies.iter().any(|&p| self.journal_path(p).is_some_and(|j| j.exists())) {
            return Err(RequestError::NoJournal { path: self.journal_path(self.policies[0]).unwrap_or_default() });
        }
        Ok((PreparedRun { request: self, full_set, set, prompts, options }, notices))
    }

    /// Each ONNX model loaded now, so a file that is not the model it should be is refused
    /// before any episode; the loaded model waits in its pool for the first episode.
    fn load_models(&self) -> Result<(), RequestError> {
        use crate::oracle::onnx::pool;
        let o = &self.options;
        let model = |option| move |source| RequestError::Model { option, source };
        if let Some(p) = &o.detector_model {
            pool::detector(Path::new(p)).map_err(model("--detector"))?;
        }
        if let Some([enc, dec]) = &o.segmenter_model {
            pool::segmenter(Path::new(enc), Path::new(dec)).map_err(model("--segmenter"))?;
        }
        if let Some(p) = &o.pointnav_model {
            pool::pointnav(Path::new(p)).map_err(model("--pointnav"))?;
        }
        Ok(())
    }

    /// A live VLM answers one request before any episode starts.
    fn ask_the_vlm(&self) -> Result<(), RequestError> {
        use crate::oracle::vlm::http;
        if let Some(h) = &self.options.vlm {
            let client = http::HttpVlm::new(h.clone(), http::api_key(), 0, Default::default()).map_err(RequestError::Vlm)?;
            client.preflight().map_err(RequestError::Vlm)?;
        }
        Ok(())
    }

    /// The results file replaces no input or trace, and its directory takes a file now,
    /// not after the whole run.
    fn check_out(&self) -> Result<(), RequestError> {
        use crate::eval::results_file::resolved;
        let Some(out) = &self.out else { return Ok(()) };
        if let Some(o) = resolved(out) {
            let input = PathBuf::from(&self.episodes);
            if resolved(&input).is_some_and(|i| i == o) {
                return Err(RequestError::OutIsInput { out: out.clone(), input });
            }
            let in_record = self.record.as_deref().and_then(resolved).is_some_and(|d| o.parent() == Some(d.as_path()));
            if in_record && o.extension().is_some_and(|x| x == "mcap") {
                return Err(RequestError::OutIsTrace { out: out.clone() });
            }
        }
        writable_dir(out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new(".")), "--out")
    }

    /// The whole episode set (before the shard is taken).
    fn episode_set(&self, probed: Option<&(Hello, Vec<EpisodeInfo>)>) -> Result<EpisodeSet, RequestError> {
        let e = self.episodes.as_str();
        if e != "sim" && !e.starts_with("sim:") {
            return Ok(EpisodeSet::from_arg_capped(e, self.caps.episode_file_bytes)?);
        }
        let Some((hello, listed)) = probed else {
            return Err(RequestError::EnvEpisodesWithoutEnv { episodes: e.into() });
        };
        let first = match e.strip_prefix("sim:") {
            Some(n) => Some(n.parse::<usize>().ok().filter(|&n| n > 0).ok_or_else(|| RequestError::EnvEpisodes { episodes: e.into() })?),
            None => None,
        };
        crate::run::exec::episode_set(hello, listed, first).map_err(|e| RequestError::Env { sim: self.sim_shown(), source: Box::new(e) })
    }

    /// `record` replaces no trace this run would write, unless `force` (or `resume`, which
    /// keeps complete ones).
    fn check_record(&self, set: &EpisodeSet) -> Result<(), RequestError> {
        let Some(dir) = self.record.as_ref().filter(|_| !(self.force || self.resume)) else { return Ok(()) };
        let existing: Vec<String> = self
            .policies
            .iter()
            .flat_map(|&p| set.episodes.iter().map(move |e| trace_file_name(&e.id, p)))
            .filter(|name| dir.join(name).exists())
            .collect();
        match existing.first() {
            Some(first) => Err(RequestError::TracesExist { dir: dir.clone(), count: existing.len(), first: first.clone() }),
            None => Ok(()),
        }
    }
}

/// The results file of `policy` in a run of `policies` policies: `out` itself for one,
/// `STEM.POLICY.json` beside it for several.
fn results_path(out: &Path, policies: usize, policy: Policy) -> PathBuf {
    if policies == 1 {
        return out.to_path_buf();
    }
    let stem = out.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_else(|| "results".into());
    out.with_file_name(format!("{stem}.{policy}.json"))
}

/// That `dir` exists and takes a new file (a probe written and removed).
pub fn writable_dir(dir: &Path, option: &'static str) -> Result<(), RequestError> {
    if !dir.is_dir() {
        return Err(RequestError::NoDirectory { option, dir: dir.to_path_buf() });
    }
    let probe = dir.join(format!(".histnav-probe-{}", std::process::id()));
    std::fs::write(&probe, b"").map_err(|source| RequestError::NotWritable { option, dir: dir.to_path_buf(), source })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

impl PreparedRun {
    /// The episodes this run (this shard) runs.
    pub fn episodes(&self) -> &EpisodeSet {
        &self.set
    }

    /// Runs every policy in turn. A stop asked for ends the run with
    /// [`RequestError::Stopped`], every finished episode journaled.
    pub fn run(&self, progress: &dyn Progress) -> Result<Finished, RequestError> {
        let r = &self.request;
        let mut runs = Vec::new();
        let mut journals = Vec::new();
        for &policy in &r.policies {
            let (results, identity, journal) = self.run_policy(policy, progress)?;
            runs.push((results, identity));
            journals.extend(journal);
        }
        Ok(Finished {
            runs,
            out: r.out.clone(),
            policies: r.policies.len(),
            journals,
            warn_unparseable_percent: r.warn_unparseable_percent,
        })
    }

    fn run_policy(&self, policy: Policy, progress: &dyn Progress) -> Result<(RunResults, RunIdentity, Option<PathBuf>), RequestError> {
        let r = &self.request;
        let cfg = self.options.config(policy, &self.prompts);
        // Which run (and shard) this is: every journal line and results file says so.
        let identity = RunIdentity::new(&cfg, &self.full_set, r.shard);
        let total = self.set.episodes.len();
        // Every finished episode is journaled beside its results file as it finishes. A run
        // stopped during one policy has no journal yet for the later ones, which a resume
        // then starts afresh.
        let (journal, start) = match r.journal_path(policy) {
            None => (None, Start::Fresh),
            Some(jp) if r.resume && jp.exists() => {
                let j = Journal::resume(&jp, &cfg, &self.set.source, &identity, r.caps.journal_bytes)?;
                let finished = j.finished();
                (Some(j), Start::Resumed { finished })
            }
            Some(jp) => {
                let j = Journal::create(&jp, &cfg, &self.set.source, &identity)?;
                (Some(j), if r.resume { Start::NotStartedBefore } else { Start::Fresh })
            }
        };
        progress.policy_started(policy, total, start);
        let on_done = |res: &EpisodeResult, art: &Artifacts| {
            if let Some(dir) = &r.render {
                let spec = self.set.episodes.iter().find(|s| s.id == res.id).expect("the result belongs to the set");
                let png = dir.join(format!("{}.{}.png", res.id, res.policy));
                crate::viz::draw_episode(spec, res, art)
                    .and_then(|c| c.save_png(&png))
                    .map_err(|e| RunError::Render { id: res.id.clone(), message: e.to_string() })?;
            }
            progress.episode_finished(policy, res);
            Ok(())
        };
        let outputs = Outputs { record: r.record.as_deref(), journal: journal.as_ref() };
        let ctx = RunContext { cfg: &cfg, options: Some(&self.options), prompts: &self.prompts };
        let ran = match &r.sim {
            Sim::Builtin => run_set(&crate::run::builtin::Builtin, ctx, &self.set, r.threads, outputs, &on_done),
            Sim::Exec { spec, skip_failed_episodes } => {
                let world = ExecWorld::new(spec.clone(), *skip_failed_episodes);
                run_set(&world, ctx, &self.set, r.threads, outputs, &on_done)
            }
        };
        progress.policy_ended(policy);
        let mut results = match ran {
            Ok(res) => res,
            Err(RunError::Stopped { done, total }) => {
                return Err(RequestError::Stopped { policy, done, total, journal: journal.map(|j| j.path().to_path_buf()) })
            }
            Err(e) => return Err(RequestError::Run(e)),
        };
        results.fingerprint = Some(identity.run.clone());
        Ok((results, identity, journal.map(|j| j.path().to_path_buf())))
    }
}

impl Finished {
    /// What changes what the rates measure, one line per policy and kind: replies that
    /// could not be parsed (above the request's share), VLM queries skipped after failing.
    pub fn warnings(&self) -> Vec<String> {
        let mut out = Vec::new();
        for (r, _) in &self.runs {
            let policy = r.config.agent.policy;
            let (u, n) = crate::eval::table::unparseable(r);
            let share = if n > 0 { 100.0 * u as f64 / n as f64 } else { 0.0 };
            if n > 0 && share > self.warn_unparseable_percent {
                out.push(format!(
                    "WARNING: {policy}: {u} of {n} VLM replies ({share:.1} %) could not be parsed, over --warn-unparseable {} %: check the server's chat template and the model's replies (docs/live.md)",
                    self.warn_unparseable_percent
                ));
            }
            let errors = r.episodes.iter().map(|e| e.vlm_errors).sum::<u32>();
            let episodes = r.episodes.iter().filter(|e| e.vlm_errors > 0).count();
            if errors > 0 {
                out.push(format!(
                    "WARNING: {policy}: {errors} VLM queries failed and were skipped in {episodes} of {} episodes (--on-vlm-error skip): those steps had no VLM guidance",
                    r.episodes.len()
                ));
            }
        }
        out
    }

    /// Writes each policy's results file (none without `out`) and then removes the
    /// journals; the paths written, in order.
    pub fn write(&self) -> Result<Vec<PathBuf>, RequestError> {
        let Some(out) = &self.out else { return Ok(Vec::new()) };
        let mut written = Vec::new();
        for (r, identity) in &self.runs {
            let path = results_path(out, self.policies, r.config.agent.policy);
            crate::eval::results_file::write(&path, &ResultsFile::of_run(identity, r.clone()))?;
            written.push(path);
        }
        for j in &self.journals {
            let _ = std::fs::remove_file(j);
        }
        Ok(written)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::results_file::read;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("histnav-request-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn small(episodes: &str, policies: &[Policy]) -> RunRequest {
        let mut r = RunRequest::new(episodes, policies);
        r.options.resolution = Some([64, 48]);
        r.options.max_steps = Some(40);
        r.threads = 2;
        r
    }

    #[test]
    fn a_request_runs_an_evaluation_and_writes_one_results_file_per_policy() {
        let d = dir("two");
        let mut r = small("builtin:2@7", &[Policy::Fbe, Policy::Vlfm]);
        r.out = Some(d.join("r.json"));
        let (prepared, _) = r.prepare().unwrap();
        assert_eq!(prepared.episodes().episodes.len(), 2);
        let finished = prepared.run(&Silent).unwrap();
        let written = finished.write().unwrap();
        assert_eq!(written, vec![d.join("r.fbe.json"), d.join("r.vlfm.json")]);
        for ((results, identity), path) in finished.runs.iter().zip(&written) {
            // The file is the run's, bound to it by its fingerprint.
            let ResultsFile::Run(back) = read(path, u64::MAX).unwrap() else { panic!("a whole run is not a shard") };
            assert_eq!(&back, results);
            assert_eq!(back.fingerprint.as_deref(), Some(identity.run.as_str()));
            assert!(!Journal::path_for(path).exists(), "the journal is removed once the results are written");
        }
    }

    #[test]
    fn a_shard_writes_its_results_wrapped_with_where_they_belong() {
        let d = dir("shard");
        let mut r = small("builtin:3@7", &[Policy::Fbe]);
        r.shard = Some("1/2".parse().unwrap());
        r.out = Some(d.join("s.json"));
        let (prepared, _) = r.prepare().unwrap();
        assert_eq!(prepared.episodes().episodes.len(), 1, "shard 1 of 2 of three episodes is the second");
        let written = prepared.run(&Silent).unwrap().write().unwrap();
        let ResultsFile::Shard(s) = read(&written[0], u64::MAX).unwrap() else { panic!("a shard's file is a shard") };
        assert_eq!((s.total, s.positions.clone()), (3, vec![1]));
    }

    #[test]
    fn a_request_that_would_do_nothing_or_lies_out_of_range_is_refused_naming_the_option() {
        let base = || small("builtin:1@7", &[Policy::Fbe]);
        let mut skill = base();
        skill.options.vlm = Some(crate::oracle::vlm::http::HttpVlmConfig::new("http://127.0.0.1:9/v1", "m"));
        skill.options.vlm_skill = Some(0.5);
        let mut switch = base();
        switch.options.paper_fallback = Some(false);
        let mut resume = base();
        resume.resume = true;
        let mut threads = base();
        threads.threads = 0;
        let mut share = base();
        share.warn_unparseable_percent = 101.0;
        let mut lambda = base();
        lambda.options.lambda = Some(f32::NAN);
        let mut correlated = base();
        correlated.options.detector_model = Some("yolo.onnx".into());
        correlated.options.perception_correlation = Some(0.5);
        let mut correlation = base();
        correlation.options.perception_correlation = Some(1.5);
        let cases = [
            (correlated, "--perception-correlation ties"),
            (correlation, "--perception-correlation must be within [0, 1]"),
            (skill, "--vlm-skill degrades"),
            (switch, "--policy fbe has none"),
            (resume, "give the same --out"),
            (threads, "--threads must be"),
            (share, "--warn-unparseable must be"),
            (lambda, "--lambda must be 0–10"),
        ];
        for (r, needle) in cases {
            let e = r.check().unwrap_err();
            assert!(e.is_bad_request() && e.to_string().contains(needle), "{e}");
        }
        let mut sim = base();
        sim.episodes = "sim:3".into();
        assert!(matches!(sim.prepare().err(), Some(RequestError::EnvEpisodesWithoutEnv { .. })));
    }

    #[test]
    fn a_record_directory_holding_this_runs_traces_is_refused_unless_forced() {
        let d = dir("record");
        let mut r = small("builtin:1@7", &[Policy::Fbe]);
        r.record = Some(d.clone());
        let (prepared, _) = r.clone().prepare().unwrap();
        prepared.run(&Silent).unwrap();
        let again = r.clone().prepare().err().expect("the trace is there");
        assert!(matches!(&again, RequestError::TracesExist { count: 1, .. }), "{again}");
        r.force = true;
        assert!(r.prepare().is_ok());
    }
}
