//! `histnav run`: runs an episode set with one or more policies in the builtin world,
//! prints the results table, writes results JSON, traces (`--record`) and pictures.

use super::{parse_bytes, ByteSize, CliError, CliResult};
use clap::parser::ValueSource;
use clap::{ArgMatches, Args};
use histnav::core::agent::{AgentConfig, OnVlmError, Policy};
use histnav::core::prompt::Prompts;
use histnav::core::verify_view::VerifyImage;
use histnav::eval::config::RunOptions;
use histnav::eval::episodes::EpisodeSet;
use histnav::eval::results::{EpisodeResult, RunResults};
use histnav::eval::table::results_table;
use histnav::oracle::env::CameraSpec;
use histnav::oracle::vlm::http::HttpVlmConfig;
use histnav::oracle::vlm::SamplingParams;
use histnav::run::set::run_set;
use histnav::run::{Artifacts, RunError};
use histnav::sim::oracles::SimVlmConfig;
use histnav::sim::OdometryNoise;
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Args, Debug)]
pub struct RunArgs {
    /// The environment: `builtin` (the simulated procedural houses) or `exec:"CMD ARGS"`, a
    /// program speaking the environment protocol on stdin/stdout (docs/env-protocol.md),
    /// e.g. exec:"histnav sim-server" or exec:"python -m histnav_env.reference".
    #[arg(long, default_value = "builtin")]
    pub sim: String,
    /// builtin:N@SEED[,misplaced=F] (N generated episodes), a path to an episode JSON file,
    /// or — with --sim exec: — `sim` (the env's own episodes) or `sim:N` (its first N).
    #[arg(long, default_value = "builtin:20@7")]
    pub episodes: String,
    /// With --sim exec: how long the env may take to answer one request, seconds.
    #[arg(long, default_value_t = histnav::run::exec::DEFAULT_TIMEOUT.as_secs_f64())]
    pub env_timeout_s: f64,
    /// With --sim exec: when the env fails in an episode (it exits, hangs, sends a
    /// malformed message), stop the run, or record the episode as failed with the cause
    /// and go on.
    #[arg(long, value_enum, default_value_t = OnEnvErrorArg::Stop)]
    pub on_env_error: OnEnvErrorArg,
    /// With --sim exec: how frames cross from the env: through a shared-memory file when
    /// the env offers it (shared; one copy per side, no trips through the kernel), or
    /// inside the messages on the pipe (pipe). Results are the same either way.
    #[arg(long, value_enum, default_value_t = EnvFramesArg::Shared)]
    pub env_frames: EnvFramesArg,
    /// full (the paper), no-history (its ablation), fbe (frontier baseline), vlfm (VLFM's
    /// policy in this world). Give several, comma separated, to compare them side by side
    /// on the same episodes.
    #[arg(long, default_value = "full", value_delimiter = ',')]
    pub policy: Vec<Policy>,
    /// Camera resolution WxH (HFOV 79°, camera at 0.88 m).
    #[arg(long, default_value_t = Resolution::default(), value_parser = parse_resolution)]
    pub resolution: Resolution,
    #[command(flatten)]
    pub server: VlmServerArgs,
    /// Sampling temperature (part of every request key).
    #[arg(long, default_value_t = SamplingParams::default().temperature)]
    pub vlm_temperature: f32,
    /// Maximum tokens per reply (part of every request key).
    #[arg(long, default_value_t = SamplingParams::default().max_tokens)]
    pub vlm_max_tokens: u32,
    /// When a VLM call fails after its retries: stop the episode (its trace stays valid up
    /// to the last completed step) or skip that query and go on without VLM guidance.
    #[arg(long, value_enum, default_value_t = OnVlmErrorArg::from(AgentConfig::default().on_vlm_error))]
    pub on_vlm_error: OnVlmErrorArg,
    /// Fraction of simulated-VLM replies that are malformed.
    #[arg(long, default_value_t = SimVlmConfig::default().malformed_rate)]
    pub vlm_malformed_rate: f64,
    /// The simulated VLM's semantic skill, 0–1: 1 scores from what it sees, 0 gives
    /// uninformative scores (every action 0.5 before noise), in between the blend.
    #[arg(long, default_value_t = SimVlmConfig::default().skill)]
    pub vlm_skill: f64,
    /// What a verification request shows the VLM: the frame with the detection's box drawn
    /// in red (boxed), the box and a margin cut out (crop), or both images (both).
    #[arg(long, value_enum, default_value_t = VerifyImageArg::Boxed)]
    pub verify_image: VerifyImageArg,
    /// The detector: `sim` (the simulated detector) or `onnx:PATH` (a YOLO-family COCO export
    /// with input `images` [1,3,S,S] and output `output` [1,N,85]; needs ORT_DYLIB_PATH).
    #[arg(long, default_value = "sim")]
    pub detector: String,
    /// The segmenter: `sim` (the simulated segmenter) or `onnx:ENCODER,DECODER` (a Mobile-SAM
    /// export: encoder input `image` [1,3,S,S]; SAM's decoder signature; see docs/live.md).
    #[arg(long, default_value = "sim")]
    pub segmenter: String,
    /// The point navigator: `geometric` (the planner, default) or `onnx:PATH` (a PointNav
    /// policy export such as VER: depth, pointgoal, rnn_hidden, prev_action, mask → logits,
    /// rnn_hidden_out; see docs/live.md).
    #[arg(long, default_value = "geometric")]
    pub pointnav: String,
    /// Intra-op threads of each ONNX model session, 1–64 (1: episodes in parallel do not
    /// oversubscribe the cores).
    #[arg(long, default_value_t = histnav::oracle::onnx::OnnxOptions::default().intra_threads)]
    pub onnx_threads: usize,
    /// Where the ONNX models run: cpu, or cuda (needs ONNX Runtime with CUDA: the
    /// onnxruntime-gpu wheel's library in ORT_DYLIB_PATH; see docs/live.md).
    #[arg(long, value_enum, default_value_t = OnnxProviderArg::Cpu)]
    pub onnx_provider: OnnxProviderArg,
    /// Override the prompt templates with DIR/action_scores.txt and DIR/verify.txt.
    #[arg(long)]
    pub prompts: Option<PathBuf>,
    /// Results JSON. With several policies, one file per policy: STEM.POLICY.json.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write one top-down PNG per episode into DIR.
    #[arg(long)]
    pub render: Option<PathBuf>,
    /// Run only shard I of N: every N-th episode of the set, starting at I. The results
    /// file then records where its episodes belong; `histnav eval merge` joins shards.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<histnav::eval::shard::Shard>,
    /// Record every episode into DIR as an MCAP trace (`<id>.<policy>.mcap`). A trace of
    /// this run that is there already is not replaced unless --force.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Replace traces of this run already in the --record directory.
    #[arg(long)]
    pub force: bool,
    /// Continue an interrupted run (the same command, with --resume): the episodes its
    /// journal (`<out>.journal`, beside --out) holds — with a complete trace, when
    /// recording — are not run again. The results are the bytes an uninterrupted run
    /// writes. Needs --out.
    #[arg(long)]
    pub resume: bool,
    /// CPU threads, 1–1024: at most this many episodes compute at once (results do not
    /// depend on this). With a live VLM, more episodes may be in progress, waiting on the
    /// server without holding a thread's CPU (see --vlm-concurrency).
    #[arg(long, default_value_t = default_threads(), value_parser = parse_threads)]
    pub threads: usize,
    /// Run seed (simulated oracles, odometry noise).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Odometry noise: standard deviation per motion, metres (yaw: a tenth of it, radians).
    #[arg(long, default_value_t = OdometryNoise::default().xy_m)]
    pub odometry_noise: f64,
    /// Agent map size in cells per side (5 cm cells).
    #[arg(long, default_value_t = AgentConfig::default().map.size)]
    pub map_size: usize,
    /// λ of Eq. (1): confidence decay per metre of distance.
    #[arg(long, default_value_t = AgentConfig::default().value_map.lambda)]
    pub lambda: f32,
    /// Radius of the go-backward / turn-left / turn-right sectors on the value map, metres.
    #[arg(long, default_value_t = AgentConfig::default().value_map.sector_radius_m)]
    pub sector_radius: f64,
    /// Full angular width of those sectors, degrees.
    #[arg(long, default_value_t = AgentConfig::default().value_map.sector_width_deg)]
    pub sector_width: f64,
    /// N: how many past actions go into each prompt.
    #[arg(long, default_value_t = AgentConfig::default().history_len)]
    pub history_len: usize,
    /// Ablation switch: the last N actions and the paper's history instructions in the
    /// action-score prompt (preset: on for full, off for no-history).
    #[arg(long, value_enum, value_name = "on|off")]
    pub prompt_history: Option<Switch>,
    /// Ablation switch: the paper's oscillation fallback, §II-C (preset: on for full, off
    /// for no-history).
    #[arg(long, value_enum, value_name = "on|off")]
    pub paper_fallback: Option<Switch>,
    /// Ablation switch: the flip-flop commitment — ours, not the paper's: keep the current
    /// frontier after an A, B, A, B alternation (preset: off).
    #[arg(long, value_enum, value_name = "on|off")]
    pub flip_flop: Option<Switch>,
    /// Step limit.
    #[arg(long, default_value_t = histnav::task::MAX_STEPS)]
    pub max_steps: u32,
    /// The largest episode file read (e.g. 64M, 512K).
    #[arg(long, default_value_t = ByteSize(histnav::eval::episodes::MAX_EPISODE_FILE_BYTES), value_parser = parse_bytes)]
    pub max_episode_file_bytes: ByteSize,
    /// With --sim exec: the largest episode listing read from the env.
    #[arg(long, default_value_t = ByteSize(histnav::run::exec::MAX_LISTING_BYTES), value_parser = parse_bytes)]
    pub max_env_listing_bytes: ByteSize,
    /// Warn when more than this share (%) of a policy's VLM replies cannot be parsed (a
    /// wrong chat template degrades a run without failing it).
    #[arg(long, default_value_t = 20.0, value_name = "PERCENT")]
    pub warn_unparseable: f64,
    /// The largest run journal --resume reads.
    #[arg(long, default_value_t = ByteSize(histnav::run::journal::MAX_JOURNAL_BYTES), value_parser = parse_bytes)]
    pub max_journal_bytes: ByteSize,
    /// The largest prompt template read from --prompts (each request carries it).
    #[arg(long, default_value_t = ByteSize(histnav::run::prompts::MAX_TEMPLATE_BYTES), value_parser = parse_bytes)]
    pub max_template_bytes: ByteSize,
}

/// Where the VLM answers: the simulated one or a live server (shared by `run` and
/// `replay --mode fill`).
#[derive(Args, Debug, Clone)]
pub struct VlmServerArgs {
    /// The VLM: `sim` (the simulated VLM, not a real model) or the base URL of an
    /// OpenAI-compatible server, e.g. http://127.0.0.1:8000/v1 (key from HISTNAV_API_KEY).
    /// `run` defaults to `sim`; `replay --mode fill` to the VLM the trace was recorded with.
    #[arg(long)]
    pub vlm: Option<String>,
    /// Model name the server serves (required with a URL), e.g. llava-hf/llava-v1.6-mistral-7b-hf.
    #[arg(long)]
    pub vlm_model: Option<String>,
    /// Total time allowed per VLM request, seconds.
    #[arg(long, default_value_t = HttpVlmConfig::DEFAULT_TIMEOUT_MS as f64 / 1000.0)]
    pub vlm_timeout_s: f64,
    /// Time allowed to connect, seconds.
    #[arg(long, default_value_t = HttpVlmConfig::DEFAULT_CONNECT_TIMEOUT_MS as f64 / 1000.0)]
    pub vlm_connect_timeout_s: f64,
    /// Retries after a 429, a 5xx, a timeout or a connection error.
    #[arg(long, default_value_t = HttpVlmConfig::DEFAULT_RETRIES)]
    pub vlm_retries: u32,
    /// Most VLM requests in flight at once, across all episodes, whatever --threads is:
    /// the run keeps max(this, --threads) episodes in progress, at most --threads of them
    /// computing. Results and traces do not depend on it (a batching server's answers
    /// may: docs/live.md).
    #[arg(long, default_value_t = HttpVlmConfig::DEFAULT_CONCURRENCY)]
    pub vlm_concurrency: usize,
    /// The largest response body read from the server (a reply is a few hundred bytes).
    #[arg(long, default_value_t = ByteSize(histnav::oracle::vlm::http::MAX_REPLY_BYTES), value_parser = parse_bytes)]
    pub vlm_max_reply_bytes: ByteSize,
}

impl VlmServerArgs {
    /// The HTTP client configuration, None for `sim`, or a usage error.
    pub fn http(&self) -> Result<Option<HttpVlmConfig>, CliError> {
        let url = self.vlm.as_deref().unwrap_or("sim");
        if url == "sim" {
            return Ok(None);
        }
        if histnav::oracle::vlm::http::has_credentials(url) {
            return Err(CliError::usage(anyhow::anyhow!(
                "--vlm: the URL carries credentials; remove them and put the key in {} (it is sent as a header and never recorded)",
                histnav::oracle::vlm::http::API_KEY_ENV
            )));
        }
        if !(url.starts_with("http://") || url.starts_with("https://")) {
            return Err(CliError::usage(anyhow::anyhow!(
                "--vlm `{url}`: give `sim` (the simulated VLM) or an http(s):// base URL of an OpenAI-compatible server"
            )));
        }
        let model = self
            .vlm_model
            .clone()
            .ok_or_else(|| CliError::usage(anyhow::anyhow!("--vlm {url} needs --vlm-model NAME (the model the server serves)")))?;
        let seconds = |s: f64| s > 0.0 && s <= 86_400.0;
        if !(seconds(self.vlm_timeout_s) && seconds(self.vlm_connect_timeout_s)) || self.vlm_concurrency == 0 {
            return Err(CliError::usage(anyhow::anyhow!(
                "--vlm-timeout-s and --vlm-connect-timeout-s must be within (0, 86400] seconds, and --vlm-concurrency positive"
            )));
        }
        let mut h = HttpVlmConfig::new(url, &model);
        h.timeout_ms = (self.vlm_timeout_s * 1000.0) as u64;
        h.connect_timeout_ms = (self.vlm_connect_timeout_s * 1000.0) as u64;
        h.retries = self.vlm_retries;
        h.concurrency = self.vlm_concurrency;
        h.max_reply_bytes = self.vlm_max_reply_bytes.0;
        Ok(Some(h))
    }
}

/// `onnx:PATH[,PATH…]` with exactly `n` existing files, the runtime loadable; None for
/// `default`.
pub fn onnx_models(flag: &str, value: &str, default: &str, n: usize) -> Result<Option<Vec<String>>, CliError> {
    if value == default {
        return Ok(None);
    }
    let form = if n == 1 { "onnx:PATH" } else { "onnx:ENCODER,DECODER" };
    let Some(rest) = value.strip_prefix("onnx:") else {
        return Err(CliError::usage(anyhow::anyhow!("{flag} `{value}`: give `{default}` or `{form}`")));
    };
    let paths: Vec<String> = rest.split(',').map(str::to_string).collect();
    if paths.len() != n || paths.iter().any(|p| p.is_empty()) {
        return Err(CliError::usage(anyhow::anyhow!("{flag} `{value}`: expected {form}")));
    }
    for p in &paths {
        if !std::path::Path::new(p).is_file() {
            return Err(CliError::usage(anyhow::anyhow!("{flag} {value}: {p}: no such file")));
        }
    }
    histnav::oracle::onnx::environment().map_err(CliError::usage)?;
    Ok(Some(paths))
}

/// `--onnx-provider`.
#[derive(Copy, Clone, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum OnnxProviderArg {
    Cpu,
    Cuda,
}

/// `--env-frames`.
#[derive(Copy, Clone, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EnvFramesArg {
    Shared,
    Pipe,
}

/// `--on-env-error`.
#[derive(Copy, Clone, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum OnEnvErrorArg {
    Stop,
    Skip,
}

/// `--verify-image`.
#[derive(Copy, Clone, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum VerifyImageArg {
    Boxed,
    Crop,
    Both,
}

impl From<VerifyImageArg> for VerifyImage {
    fn from(v: VerifyImageArg) -> Self {
        match v {
            VerifyImageArg::Boxed => VerifyImage::Boxed,
            VerifyImageArg::Crop => VerifyImage::Crop,
            VerifyImageArg::Both => VerifyImage::Both,
        }
    }
}

/// A component switch.
#[derive(Copy, Clone, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Switch {
    On,
    Off,
}

impl Switch {
    fn on(self) -> bool {
        self == Switch::On
    }
}

#[derive(Copy, Clone, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum OnVlmErrorArg {
    Stop,
    Skip,
}

impl From<OnVlmError> for OnVlmErrorArg {
    fn from(e: OnVlmError) -> Self {
        match e {
            OnVlmError::Stop => OnVlmErrorArg::Stop,
            OnVlmError::Skip => OnVlmErrorArg::Skip,
        }
    }
}

impl From<OnVlmErrorArg> for OnVlmError {
    fn from(e: OnVlmErrorArg) -> Self {
        match e {
            OnVlmErrorArg::Stop => OnVlmError::Stop,
            OnVlmErrorArg::Skip => OnVlmError::Skip,
        }
    }
}

/// A camera resolution, `WxH`.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct Resolution(pub u32, pub u32);

impl Default for Resolution {
    /// The library's camera (Habitat's HM3D sensor).
    fn default() -> Self {
        let c = CameraSpec::default();
        Resolution(c.width, c.height)
    }
}

impl std::fmt::Display for Resolution {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{}", self.0, self.1)
    }
}

/// That `dir` exists and takes a new file (a probe written and removed), else a usage
/// error naming `flag`.
pub fn writable_dir(dir: &std::path::Path, flag: &str) -> Result<(), CliError> {
    if !dir.is_dir() {
        return Err(CliError::usage(anyhow::anyhow!("{flag}: directory {} does not exist", dir.display())));
    }
    let probe = dir.join(format!(".histnav-probe-{}", std::process::id()));
    std::fs::write(&probe, b"").map_err(|e| CliError::usage(anyhow::anyhow!("{flag}: cannot write into {}: {e}", dir.display())))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get()).min(MAX_THREADS)
}

/// More worker threads than this is a mistake, not a machine.
pub const MAX_THREADS: usize = 1024;

/// `--threads`: 1 to [`MAX_THREADS`].
pub fn parse_threads(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(n) if (1..=MAX_THREADS).contains(&n) => Ok(n),
        _ => Err(format!("`{s}`: give a number of threads from 1 to {MAX_THREADS}")),
    }
}

pub fn parse_resolution(s: &str) -> Result<Resolution, String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| format!("`{s}` is not WxH (e.g. 640x480)"))?;
    let w: u32 = w.trim().parse().map_err(|_| format!("`{s}`: width is not a number"))?;
    let h: u32 = h.trim().parse().map_err(|_| format!("`{s}`: height is not a number"))?;
    if !(16..=4096).contains(&w) || !(12..=4096).contains(&h) {
        return Err(format!("`{s}`: width must be 16–4096 and height 12–4096 pixels"));
    }
    Ok(Resolution(w, h))
}

/// The options given on the command line (not left at their defaults), as the library
/// records them: a replay rebuilds the configuration from these over today's defaults.
fn explicit_options(a: &RunArgs, m: &ArgMatches, http: Option<HttpVlmConfig>, models: Models) -> RunOptions {
    options_where(a, |id| matches!(m.value_source(id), Some(ValueSource::CommandLine | ValueSource::EnvVariable)), http, models)
}

/// The options `pick` names, with their values in `a`.
fn options_where(a: &RunArgs, pick: impl Fn(&str) -> bool, http: Option<HttpVlmConfig>, models: Models) -> RunOptions {
    RunOptions {
        resolution: pick("resolution").then_some([a.resolution.0, a.resolution.1]),
        seed: pick("seed").then_some(a.seed),
        max_steps: pick("max_steps").then_some(a.max_steps),
        map_size: pick("map_size").then_some(a.map_size),
        lambda: pick("lambda").then_some(a.lambda),
        sector_radius: pick("sector_radius").then_some(a.sector_radius),
        sector_width: pick("sector_width").then_some(a.sector_width),
        history_len: pick("history_len").then_some(a.history_len),
        odometry_noise: pick("odometry_noise").then_some(a.odometry_noise),
        vlm_temperature: pick("vlm_temperature").then_some(a.vlm_temperature),
        vlm_max_tokens: pick("vlm_max_tokens").then_some(a.vlm_max_tokens),
        vlm_malformed_rate: pick("vlm_malformed_rate").then_some(a.vlm_malformed_rate),
        vlm_skill: pick("vlm_skill").then_some(a.vlm_skill),
        verify_image: pick("verify_image").then_some(a.verify_image.into()),
        on_vlm_error: pick("on_vlm_error").then_some(a.on_vlm_error.into()),
        prompt_history: a.prompt_history.map(Switch::on),
        paper_fallback: a.paper_fallback.map(Switch::on),
        flip_flop: a.flip_flop.map(Switch::on),
        vlm: http,
        detector_model: models.detector,
        segmenter_model: models.segmenter,
        pointnav_model: models.pointnav,
        prompts_dir: a.prompts.as_ref().map(|d| d.display().to_string()),
        sim: None,
        camera: None,
        obstacle_band_m: None,
    }
}

/// The ONNX model files given (`onnx:` options).
struct Models {
    detector: Option<String>,
    segmenter: Option<[String; 2]>,
    pointnav: Option<String>,
}

pub fn run(a: RunArgs, m: &ArgMatches) -> CliResult {
    let exec = match a.sim.as_str() {
        "builtin" => None,
        s if s.starts_with("exec:") => {
            if !(a.env_timeout_s > 0.0 && a.env_timeout_s <= 86_400.0) {
                return Err(CliError::usage(anyhow::anyhow!("--env-timeout-s must be within (0, 86400]")));
            }
            let mut spec = histnav::run::exec::ExecSpec::parse(&s[5..], std::time::Duration::from_secs_f64(a.env_timeout_s))
                .map_err(|e| CliError::usage(anyhow::anyhow!("--sim {s}: {e}")))?;
            spec.shared_frames = a.env_frames == EnvFramesArg::Shared;
            Some(spec)
        }
        s => {
            return Err(CliError::usage(anyhow::anyhow!(
                "unknown --sim `{s}`: give `builtin` (the simulated houses) or exec:\"CMD ARGS\" (an env speaking docs/env-protocol.md)"
            )))
        }
    };
    // An env in another process: writing to one that has exited must be an error to
    // report, not the end of histnav (main.rs restores SIGPIPE's default for `| head`).
    #[cfg(unix)]
    if exec.is_some() {
        // SAFETY: setting a signal's disposition before this run starts any thread.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_IGN);
        }
        histnav::protocol::keep_large_buffers();
    }
    // An env in another process: it is asked what it is before any episode.
    let probed = match &exec {
        Some(spec) => Some(
            histnav::run::exec::probe(spec, a.max_env_listing_bytes.0)
                .map_err(|e| CliError::usage(anyhow::anyhow!("--sim {}: {e}", a.sim)))?,
        ),
        None => None,
    };
    let http = a.server.http()?;
    // Options that would do nothing are refused, naming the option.
    if http.is_none() && a.server.vlm_model.is_some() {
        return Err(CliError::usage(anyhow::anyhow!(
            "--vlm-model names the model a live server serves; it needs --vlm URL (the simulated VLM has no model to name)"
        )));
    }
    if let Some((hello, _)) = &probed {
        let (w, h) = (hello.camera.width, hello.camera.height);
        if m.value_source("resolution") == Some(ValueSource::CommandLine) && (a.resolution.0, a.resolution.1) != (w, h) {
            eprintln!(
                "WARNING: --resolution {} is not used: with --sim exec: the camera is the env's own, {w}×{h} by its hello (set it in the env's options)",
                a.resolution
            );
        }
    }
    if !(0.0..=100.0).contains(&a.warn_unparseable) {
        return Err(CliError::usage(anyhow::anyhow!("--warn-unparseable is a share of replies, 0–100 %")));
    }
    if !(a.vlm_temperature.is_finite() && a.vlm_temperature >= 0.0) {
        return Err(CliError::usage(anyhow::anyhow!("--vlm-temperature must be a finite number ≥ 0, not {}", a.vlm_temperature)));
    }
    if !(0.0..=1.0).contains(&a.vlm_malformed_rate) {
        return Err(CliError::usage(anyhow::anyhow!("--vlm-malformed-rate must be within [0, 1]")));
    }
    if !(0.0..=1.0).contains(&a.vlm_skill) {
        return Err(CliError::usage(anyhow::anyhow!(
            "--vlm-skill must be within [0, 1] (1: the simulated VLM's full skill, 0: uninformative scores)"
        )));
    }
    if http.is_some() && m.value_source("vlm_skill") == Some(ValueSource::CommandLine) {
        return Err(CliError::usage(anyhow::anyhow!("--vlm-skill degrades the simulated VLM; it means nothing with a live --vlm server")));
    }
    if !(100..=4000).contains(&a.map_size) {
        return Err(CliError::usage(anyhow::anyhow!("--map-size must be 100–4000 cells")));
    }
    if a.max_steps == 0 || a.max_steps > 100_000 {
        return Err(CliError::usage(anyhow::anyhow!("--max-steps must be 1–100000")));
    }
    // Written so that NaN is out of range too.
    let in_range = (0.0..=10.0).contains(&a.lambda)
        && a.sector_radius > 0.0
        && a.sector_radius <= 10.0
        && a.sector_width > 0.0
        && a.sector_width <= 180.0;
    if !in_range {
        return Err(CliError::usage(anyhow::anyhow!("--lambda must be 0–10, --sector-radius 0–10 m, --sector-width 0–180°")));
    }
    if a.history_len == 0 || a.history_len > 100 {
        return Err(CliError::usage(anyhow::anyhow!("--history-len must be 1–100")));
    }
    if (a.prompt_history.is_some() || a.paper_fallback.is_some() || a.flip_flop.is_some()) && !a.policy.iter().any(|p| p.has_switches()) {
        return Err(CliError::usage(anyhow::anyhow!(
            "--prompt-history, --paper-fallback and --flip-flop switch mechanisms of the VLM-prompting policies (full, no-history); --policy {} has none",
            a.policy.iter().map(|p| p.as_str()).collect::<Vec<_>>().join(",")
        )));
    }
    if !(0.0..=1.0).contains(&a.odometry_noise) {
        return Err(CliError::usage(anyhow::anyhow!("--odometry-noise must be within [0, 1] metres")));
    }
    if !(1..=64).contains(&a.onnx_threads) {
        return Err(CliError::usage(anyhow::anyhow!("--onnx-threads must be 1–64")));
    }
    histnav::oracle::onnx::set_options(histnav::oracle::onnx::OnnxOptions {
        intra_threads: a.onnx_threads,
        provider: match a.onnx_provider {
            OnnxProviderArg::Cpu => histnav::oracle::onnx::Provider::Cpu,
            OnnxProviderArg::Cuda => histnav::oracle::onnx::Provider::Cuda,
        },
    });
    let detector_model = onnx_models("--detector", &a.detector, "sim", 1)?.map(|mut p| p.remove(0));
    let segmenter_model = onnx_models("--segmenter", &a.segmenter, "sim", 2)?.map(|p| [p[0].clone(), p[1].clone()]);
    let pointnav_model = onnx_models("--pointnav", &a.pointnav, "geometric", 1)?.map(|mut p| p.remove(0));
    // Load each model now, so a file that is not the model it should be is a usage error
    // before any episode starts; the loaded model waits in its pool for the first episode.
    use histnav::oracle::onnx::pool;
    if let Some(p) = &detector_model {
        pool::detector(std::path::Path::new(p)).map_err(|e| CliError::usage(anyhow::anyhow!("--detector: {e}")))?;
    }
    if let Some([enc, dec]) = &segmenter_model {
        pool::segmenter(std::path::Path::new(enc), std::path::Path::new(dec))
            .map_err(|e| CliError::usage(anyhow::anyhow!("--segmenter: {e}")))?;
    }
    if let Some(p) = &pointnav_model {
        pool::pointnav(std::path::Path::new(p)).map_err(|e| CliError::usage(anyhow::anyhow!("--pointnav: {e}")))?;
    }
    // Preflight: a live VLM answers before any episode starts.
    if let Some(h) = &http {
        let key = std::env::var(histnav::oracle::vlm::http::API_KEY_ENV).ok().filter(|k| !k.is_empty());
        let client = histnav::oracle::vlm::http::HttpVlm::new(h.clone(), key, 0, Default::default()).map_err(CliError::usage)?;
        client.preflight().map_err(|e| CliError::usage(anyhow::anyhow!("--vlm: {e}")))?;
    }
    // Preflight: the results file's directory takes a file now, not after the whole run.
    if let Some(out) = &a.out {
        // Nor is a results file written over an input or another output of the run.
        super::refuse_overwriting_inputs(out, "--out", &[PathBuf::from(&a.episodes)])?;
        if let (Some(dir), Some(o)) = (&a.record, super::resolved(out)) {
            let in_record = super::resolved(dir).is_some_and(|d| o.parent() == Some(d.as_path()));
            if in_record && o.extension().is_some_and(|x| x == "mcap") {
                return Err(CliError::usage(anyhow::anyhow!(
                    "--out {} is in the --record directory and named like a trace: it would overwrite a recorded episode; give another path",
                    out.display()
                )));
            }
        }
        writable_dir(out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(std::path::Path::new(".")), "--out")?;
    }
    let full_set = match (&exec, a.episodes.as_str()) {
        (Some(_), e) if e == "sim" || e.starts_with("sim:") => {
            let first = match e.strip_prefix("sim:") {
                Some(n) => Some(
                    n.parse::<usize>()
                        .ok()
                        .filter(|&n| n > 0)
                        .ok_or_else(|| CliError::usage(anyhow::anyhow!("--episodes {e}: give sim or sim:N with N ≥ 1")))?,
                ),
                None => None,
            };
            let (hello, listed) = probed.as_ref().expect("an exec env is probed first");
            histnav::run::exec::episode_set(hello, listed, first).map_err(|e| CliError::usage(anyhow::anyhow!("--sim {}: {e}", a.sim)))?
        }
        (None, e) if e == "sim" || e.starts_with("sim:") => {
            return Err(CliError::usage(anyhow::anyhow!("--episodes {e} takes the episodes of an env: it needs --sim exec:\"CMD\"")))
        }
        _ => EpisodeSet::from_arg_capped(&a.episodes, a.max_episode_file_bytes.0).map_err(CliError::usage)?,
    };
    let positions: Vec<usize> = match a.shard {
        Some(s) => s.positions(full_set.episodes.len()),
        None => (0..full_set.episodes.len()).collect(),
    };
    let set = EpisodeSet { source: full_set.source.clone(), episodes: positions.iter().map(|&i| full_set.episodes[i].clone()).collect() };
    // Preflight: --record never replaces a trace this run would write, unless --force.
    if let (Some(dir), false) = (&a.record, a.force || a.resume) {
        let existing: Vec<String> = a
            .policy
            .iter()
            .flat_map(|&p| set.episodes.iter().map(move |e| histnav::run::set::trace_file_name(&e.id, p)))
            .filter(|name| dir.join(name).exists())
            .collect();
        if let Some(first) = existing.first() {
            return Err(CliError::usage(anyhow::anyhow!(
                "--record {}: {} of this run's traces are there already ({first}, …); give another directory, or --force to replace them",
                dir.display(),
                existing.len()
            )));
        }
    }
    let prompts = Arc::new(match &a.prompts {
        Some(dir) => histnav::run::prompts::load_capped(dir, a.max_template_bytes.0).map_err(CliError::usage)?,
        None => {
            if let Some(w) = histnav::run::prompts::unbuilt_edits() {
                eprintln!("{w}");
            }
            Prompts::default()
        }
    });
    if let Some(dir) = &a.render {
        std::fs::create_dir_all(dir)
            .map_err(|e| CliError::usage(anyhow::anyhow!("cannot create --render directory {}: {e}", dir.display())))?;
    }
    let mut options =
        explicit_options(&a, m, http, Models { detector: detector_model, segmenter: segmenter_model, pointnav: pointnav_model });
    if let Some([lo, hi]) = probed.as_ref().and_then(|(h, _)| h.obstacle_band_m) {
        if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo < hi && hi <= 5.0) {
            return Err(CliError::usage(anyhow::anyhow!(
                "--sim {}: the env asks for the obstacle band {lo}–{hi} m, which is not a band",
                a.sim
            )));
        }
    }
    if let (Some(spec), Some((hello, _))) = (&exec, &probed) {
        // The env's camera is the run's; its name is the run's sim.
        options.sim = Some(format!("{} {} (exec: {})", hello.name, hello.version, spec.display()));
        options.camera = Some(hello.camera);
        options.resolution = None;
        options.obstacle_band_m = hello.obstacle_band_m;
    }
    if a.resume && a.out.is_none() {
        return Err(CliError::usage(anyhow::anyhow!("--resume continues the run whose results go to --out: give the same --out")));
    }
    // The results file of each policy (one policy: --out itself).
    let results_path = |policy: Policy| {
        a.out.as_ref().map(|out| {
            if a.policy.len() == 1 {
                out.clone()
            } else {
                let stem = out.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_else(|| "results".into());
                out.with_file_name(format!("{stem}.{policy}.json"))
            }
        })
    };
    // Policies run one after another, each journaled: a run stopped during one policy has
    // no journal yet for the later ones, which --resume then starts afresh.
    let journal_of = |policy: Policy| results_path(policy).map(|p| histnav::run::journal::Journal::path_for(&p));
    if a.resume && !a.policy.iter().any(|&p| journal_of(p).is_some_and(|j| j.exists())) {
        let jp = journal_of(a.policy[0]).unwrap_or_default();
        return Err(CliError::usage(anyhow::anyhow!("--resume: no journal at {} (was this run started with this --out?)", jp.display())));
    }
    let mut all: Vec<RunResults> = Vec::new();
    let mut identities = Vec::new();
    let mut journals = Vec::new();
    for &policy in &a.policy {
        let cfg = options.config(policy, &prompts);
        // Which run (and shard) this is: every journal line and results file says so.
        let identity = histnav::eval::fingerprint::RunIdentity::new(&cfg, &full_set, a.shard);
        // Every finished episode is journaled beside its results file as it finishes.
        let journal = match journal_of(policy) {
            None => None,
            Some(jp) => Some(if a.resume && jp.exists() {
                let j = histnav::run::journal::Journal::resume(&jp, &cfg, &set.source, &identity, a.max_journal_bytes.0)
                    .map_err(CliError::usage)?;
                eprintln!("{policy}: resuming, {} of {} episodes finished already", j.finished(), set.episodes.len());
                j
            } else {
                if a.resume {
                    eprintln!("{policy}: resuming, not started before: all {} episodes to run", set.episodes.len());
                }
                histnav::run::journal::Journal::create(&jp, &cfg, &set.source, &identity).map_err(CliError::usage)?
            }),
        };
        let bar = indicatif::ProgressBar::new(set.episodes.len() as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{prefix:>12} [{bar:30}] {pos}/{len} episodes {elapsed_precise} eta {eta} {msg}")
                .expect("a valid progress template")
                .progress_chars("=> "),
        );
        bar.set_prefix(policy.as_str());
        let render = a.render.clone();
        let specs = set.episodes.clone();
        let terminal = std::io::IsTerminal::is_terminal(&std::io::stderr());
        let done = std::sync::atomic::AtomicUsize::new(0);
        #[allow(clippy::disallowed_methods, reason = "the progress line's elapsed time: shown, never recorded")]
        let started = std::time::Instant::now();
        let on_done = |r: &EpisodeResult, art: Artifacts| {
            if let Some(dir) = &render {
                let spec = specs.iter().find(|s| s.id == r.id).expect("the result belongs to the set");
                let png = dir.join(format!("{}.{}.png", r.id, r.policy));
                histnav::viz::draw_episode(spec, r, &art)
                    .and_then(|c| c.save_png(&png))
                    .map_err(|message| RunError::Render { id: r.id.clone(), message })?;
            }
            bar.inc(1);
            bar.set_message(if r.success { "last: success" } else { "last: failure" });
            // No terminal (a batch job's log): a plain line every tenth of the set.
            if !terminal {
                let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                let total = specs.len();
                if n == total || n.is_multiple_of(total.div_ceil(10).max(1)) {
                    eprintln!("{policy}: {n}/{total} episodes ({} s)", started.elapsed().as_secs());
                }
            }
            Ok(())
        };
        let outputs = histnav::run::set::Outputs { record: a.record.as_deref(), journal: journal.as_ref() };
        let ran = match &exec {
            None => run_set(&histnav::run::builtin::Builtin, &cfg, Some(&options), &prompts, &set, a.threads, outputs, &on_done),
            Some(spec) => {
                let world = histnav::run::exec::ExecWorld::new(spec.clone(), a.on_env_error == OnEnvErrorArg::Skip);
                run_set(&world, &cfg, Some(&options), &prompts, &set, a.threads, outputs, &on_done)
            }
        };
        let mut res = match ran {
            Ok(r) => r,
            Err(RunError::Stopped { done, total }) => {
                bar.finish_and_clear();
                let kept = journal.as_ref().map(|j| format!(", journaled in {}", j.path().display())).unwrap_or_default();
                eprintln!("stopped: {policy}: {done} of {total} episodes finished{kept}; run the same command with --resume to finish");
                return Err(CliError::quiet(130));
            }
            Err(e) => return Err(CliError::failure(e)),
        };
        bar.finish_and_clear();
        res.fingerprint = Some(identity.run.clone());
        all.push(res);
        identities.push(identity);
        journals.extend(journal.map(|j| j.path().to_path_buf()));
    }
    let refs: Vec<&RunResults> = all.iter().collect();
    print!("{}", results_table(&refs));
    // Skipped VLM failures change what the rates measure: say so, loudly.
    for r in &all {
        let (u, n) = histnav::eval::table::unparseable(r);
        if n > 0 && 100.0 * u as f64 / n as f64 > a.warn_unparseable {
            eprintln!(
                "WARNING: {}: {u} of {n} VLM replies ({:.1} %) could not be parsed, over --warn-unparseable {} %: check the server's chat template and the model's replies (docs/live.md)",
                r.config.agent.policy,
                100.0 * u as f64 / n as f64,
                a.warn_unparseable
            );
        }
        let (errors, episodes) =
            (r.episodes.iter().map(|e| e.vlm_errors).sum::<u32>(), r.episodes.iter().filter(|e| e.vlm_errors > 0).count());
        if errors > 0 {
            eprintln!(
                "WARNING: {}: {errors} VLM queries failed and were skipped in {episodes} of {} episodes (--on-vlm-error skip): those steps had no VLM guidance",
                r.config.agent.policy,
                r.episodes.len()
            );
        }
    }
    if a.out.is_some() {
        use histnav::eval::results_file::{write, ResultsFile};
        for (r, identity) in all.iter().zip(&identities) {
            let path = results_path(r.config.agent.policy).expect("--out is given");
            let file = match histnav::eval::shard_results::ShardResults::new(identity, r.clone()) {
                Some(shard) => ResultsFile::Shard(shard),
                None => ResultsFile::Run(r.clone()),
            };
            write(&path, &file).map_err(CliError::failure)?;
            eprintln!("wrote {}", path.display());
        }
        // The results are written: the journals have done their job.
        for j in journals {
            let _ = std::fs::remove_file(j);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::{CommandFactory, FromArgMatches};

    fn parse(args: &[&str]) -> (RunArgs, ArgMatches) {
        let m = crate::cli::Cli::command().try_get_matches_from(args).unwrap();
        let sub = m.subcommand_matches("run").unwrap().clone();
        match crate::cli::Cli::from_arg_matches(&m).unwrap().cmd {
            crate::cli::Command::Run(a) => (a, sub),
            _ => unreachable!(),
        }
    }

    fn none() -> Models {
        Models { detector: None, segmenter: None, pointnav: None }
    }

    #[test]
    fn every_default_the_cli_shows_is_the_librarys() {
        // Taking every option at the value clap defaults it to gives the configuration the
        // library builds with no option at all: one source for every default.
        let (a, m) = parse(&["histnav", "run"]);
        let prompts = Prompts::default();
        let all = options_where(&a, |_| true, None, none());
        let given = explicit_options(&a, &m, None, none());
        assert_eq!(given, RunOptions::default(), "no option was given");
        for policy in [Policy::Full, Policy::NoHistory, Policy::Fbe] {
            assert_eq!(all.config(policy, &prompts), RunOptions::default().config(policy, &prompts), "{policy}");
        }
        let server = HttpVlmConfig::new("http://x/v1", "m");
        let h = a.server.clone();
        assert_eq!((h.vlm_timeout_s * 1000.0) as u64, server.timeout_ms);
        assert_eq!((h.vlm_connect_timeout_s * 1000.0) as u64, server.connect_timeout_ms);
        assert_eq!((h.vlm_retries, h.vlm_concurrency), (server.retries, server.concurrency));
    }

    #[test]
    fn only_the_options_given_are_recorded() {
        let (a, m) = parse(&["histnav", "run", "--lambda", "0.25", "--resolution", "160x120", "--seed", "0"]);
        let o = explicit_options(&a, &m, None, none());
        assert_eq!(o, RunOptions { lambda: Some(0.25), resolution: Some([160, 120]), seed: Some(0), ..RunOptions::default() });
    }
}
