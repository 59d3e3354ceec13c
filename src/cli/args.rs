//! The arguments and parsers more than one verb takes: size caps, threads, camera
//! resolution, the VLM server, ONNX model files, trace paths, standard input, and the
//! guard that keeps an output off an input.

use super::CliError;
use clap::Args;
use histnav::oracle::env::CameraSpec;
use histnav::oracle::vlm::http::HttpVlmConfig;
use std::path::PathBuf;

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

/// `--threads`' default: the machine's cores.
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get()).min(histnav::run::sched::MAX_THREADS)
}

/// `--threads`: 1 to [`histnav::run::sched::MAX_THREADS`].
pub fn parse_threads(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(n) if (1..=histnav::run::sched::MAX_THREADS).contains(&n) => Ok(n),
        _ => Err(format!("`{s}`: give a number of threads from 1 to {}", histnav::run::sched::MAX_THREADS)),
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

/// Refuses an output (given as `flag`) that is, by its resolved path, one of `inputs`:
/// writing it would destroy what the command reads.
pub fn refuse_overwriting_inputs(out: &std::path::Path, flag: &str, inputs: &[PathBuf]) -> Result<(), CliError> {
    let Some(o) = histnav::eval::results_file::resolved(out) else { return Ok(()) };
    for i in inputs {
        if histnav::eval::results_file::resolved(i).is_some_and(|i| i == o) {
            return Err(CliError::usage(anyhow::anyhow!(
                "{flag} {} is one of the command's inputs ({}): writing it would destroy it; give another path",
                out.display(),
                i.display()
            )));
        }
    }
    Ok(())
}

/// Every *.mcap under the given paths, sorted within each directory.
pub fn trace_files(paths: &[PathBuf]) -> Result<Vec<PathBuf>, CliError> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            let mut v: Vec<PathBuf> = std::fs::read_dir(p)
                .map_err(|e| CliError::usage(anyhow::anyhow!("cannot read {}: {e}", p.display())))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|x| x == "mcap"))
                .collect();
            v.sort();
            out.extend(v);
        } else if p.exists() {
            out.push(p.clone());
        } else {
            return Err(CliError::usage(anyhow::anyhow!("{}: no such file or directory", p.display())));
        }
    }
    if out.is_empty() {
        return Err(CliError::usage(anyhow::anyhow!("no .mcap traces found in {:?}", paths)));
    }
    Ok(out)
}

/// The most bytes a verb reads from its standard input by default (a reply, a list of
/// actions; `--max-stdin-bytes` sets another cap).
pub const MAX_STDIN_BYTES: u64 = 1 << 20;

/// A size cap given on the command line: bytes, or with a binary suffix (`64K`, `1M`,
/// `2G`; `KiB`/`MiB`/`GiB` and `KB`/`MB`/`GB` read the same).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ByteSize(pub u64);

impl std::fmt::Display for ByteSize {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let n = self.0;
        match n {
            n if n >= 1 << 30 && n % (1 << 30) == 0 => write!(f, "{}G", n >> 30),
            n if n >= 1 << 20 && n % (1 << 20) == 0 => write!(f, "{}M", n >> 20),
            n if n >= 1 << 10 && n % (1 << 10) == 0 => write!(f, "{}K", n >> 10),
            n => write!(f, "{n}"),
        }
    }
}

/// The most any cap may be set to (a cap is there to bound memory).
pub const MAX_CAP_BYTES: u64 = 16 << 30;

pub fn parse_bytes(s: &str) -> Result<ByteSize, String> {
    let t = s.trim();
    let digits = t.find(|c: char| !c.is_ascii_digit()).unwrap_or(t.len());
    let (num, unit) = t.split_at(digits);
    let shift = match unit.trim().to_ascii_uppercase().as_str() {
        "" | "B" => 0,
        "K" | "KB" | "KIB" => 10,
        "M" | "MB" | "MIB" => 20,
        "G" | "GB" | "GIB" => 30,
        _ => return Err(format!("`{s}`: give a size such as 1048576, 64K, 1M or 2G")),
    };
    let n: u64 = num.parse().map_err(|_| format!("`{s}`: give a size such as 1048576, 64K, 1M or 2G"))?;
    match n.checked_shl(shift).filter(|v| v >> shift == n) {
        Some(v) if (1..=MAX_CAP_BYTES).contains(&v) => Ok(ByteSize(v)),
        _ => Err(format!("`{s}`: a cap is 1 byte to 16G")),
    }
}

/// Standard input, at most `cap` bytes (more is a usage error, not a memory hog).
pub fn read_stdin(cap: u64) -> Result<Vec<u8>, CliError> {
    use std::io::Read;
    let mut bytes = Vec::new();
    std::io::stdin()
        .take(cap.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(|e| CliError::usage(anyhow::anyhow!("cannot read stdin: {e}")))?;
    if bytes.len() as u64 > cap {
        return Err(CliError::usage(anyhow::anyhow!(
            "stdin holds more than {}: give one reply or one list (--max-stdin-bytes raises the cap)",
            histnav::math::human_bytes(cap)
        )));
    }
    Ok(bytes)
}

/// `--max-stdin-bytes`, for the verbs that read standard input.
#[derive(clap::Args, Debug, Clone)]
pub struct StdinArgs {
    /// The most bytes read from stdin (e.g. 1M, 64K, 4096).
    #[arg(long, default_value_t = ByteSize(MAX_STDIN_BYTES), value_parser = parse_bytes)]
    pub max_stdin_bytes: ByteSize,
}
