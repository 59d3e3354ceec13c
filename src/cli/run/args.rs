//! `histnav run`'s arguments, and which of them were given: a trace records only the
//! options given, so that a replay rebuilds the configuration over today's defaults.

use super::super::args::{default_threads, parse_bytes, parse_resolution, parse_threads, ByteSize, Resolution, VlmServerArgs};
use clap::parser::ValueSource;
use clap::{ArgMatches, Args};
use histnav::core::agent::{AgentConfig, OnVlmError, Policy};
use histnav::core::verify_view::VerifyImage;
use histnav::eval::config::RunOptions;
use histnav::oracle::vlm::http::HttpVlmConfig;
use histnav::oracle::vlm::SamplingParams;
use histnav::sim::oracles::SimVlmConfig;
use histnav::sim::OdometryNoise;
use std::path::PathBuf;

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
    /// How far the simulated detector's and the simulated VLM's verification mistakes fall
    /// on the same object instances, 0–1: 0 independent, 1 both err on the instances that
    /// look most like the other category (each keeps its own error rate).
    #[arg(long, default_value_t = histnav::sim::appearance::DEFAULT_PERCEPTION_CORRELATION)]
    pub perception_correlation: f64,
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
    #[arg(long, default_value_t = histnav::request::DEFAULT_WARN_UNPARSEABLE_PERCENT, value_name = "PERCENT")]
    pub warn_unparseable: f64,
    /// The largest run journal --resume reads.
    #[arg(long, default_value_t = ByteSize(histnav::run::journal::MAX_JOURNAL_BYTES), value_parser = parse_bytes)]
    pub max_journal_bytes: ByteSize,
    /// The largest prompt template read from --prompts (each request carries it).
    #[arg(long, default_value_t = ByteSize(histnav::run::prompts::MAX_TEMPLATE_BYTES), value_parser = parse_bytes)]
    pub max_template_bytes: ByteSize,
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

/// The options given on the command line (not left at their defaults), as the library
/// records them: a replay rebuilds the configuration from these over today's defaults.
pub(super) fn explicit_options(a: &RunArgs, m: &ArgMatches, http: Option<HttpVlmConfig>, models: Models) -> RunOptions {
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
        perception_correlation: pick("perception_correlation").then_some(a.perception_correlation),
        on_vlm_error: pick("on_vlm_error").then_some(a.on_vlm_error.into()),
        prompt_history: a.prompt_history.map(Switch::on),
        paper_fallback: a.paper_fallback.map(Switch::on),
        flip_flop: a.flip_flop.map(Switch::on),
        vlm: http,
        detector_model: models.detector,
        segmenter_model: models.segmenter,
        pointnav_model: models.pointnav,
        prompts_dir: None,
        sim: None,
        camera: None,
        obstacle_band_m: None,
    }
}

/// The ONNX model files given (`onnx:` options).
pub(super) struct Models {
    pub(super) detector: Option<String>,
    pub(super) segmenter: Option<[String; 2]>,
    pub(super) pointnav: Option<String>,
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
        let prompts = histnav::core::prompt::Prompts::default();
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
