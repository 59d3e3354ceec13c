//! Argument parsing and dispatch. Usage and input errors exit with 2, failures with 1.

mod env;
mod eval;
mod export;
mod history;
mod inspect;
mod parse;
mod render_scene;
mod replay;
mod report;
mod run;
mod sim_server;

use clap::{Parser, Subcommand};
use std::path::PathBuf;

/// Zero-shot ObjectNav with a history-augmented VLM, as a deterministic record/replay
/// research framework. The builtin simulator and the simulated VLM, detector and
/// segmenter are simulations, named so everywhere.
#[derive(Parser, Debug)]
#[command(name = "histnav", version, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    pub cmd: Command,
}

// Parsed once per process: the size of the largest verb's arguments does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run an episode set with one or more policies; print the results table, write JSON.
    Run(run::RunArgs),
    /// Print an episode set (builtin:N@SEED or a JSON file) as JSON.
    Episodes {
        /// builtin:N@SEED or a path to an episode JSON file.
        spec: String,
        /// The largest episode file read (e.g. 64M, 512K, 1000000).
        #[arg(long, default_value_t = ByteSize(histnav::eval::episodes::MAX_EPISODE_FILE_BYTES), value_parser = parse_bytes)]
        max_episode_file_bytes: ByteSize,
    },
    /// Draw a builtin house top-down (rooms, doorways, objects by category, a legend).
    RenderScene(render_scene::RenderSceneArgs),
    /// Parse one VLM reply from stdin and print one JSON line.
    #[command(subcommand)]
    Parse(parse::ParseCmd),
    /// Action-history tools.
    #[command(subcommand)]
    History(history::HistoryCmd),
    /// Re-run the current code against recorded traces; verify every step's state hash.
    ///
    /// Exit 0 when everything reproduced, 1 on any divergence, 2 on unreadable input.
    Replay(replay::ReplayArgs),
    /// What a trace holds (steps, channels, blobs, bytes per step, models, prompts, result),
    /// every blob, frames included, checked against its content address.
    ///
    /// Exit 0 when every trace is complete and verified, 2 when one is damaged, partial or
    /// unreadable.
    Inspect(inspect::InspectArgs),
    /// The first step where two traces differ, side by side (exit 1 when they differ).
    Diff(inspect::DiffArgs),
    /// Evaluation tools: merge shards, compare runs.
    #[command(subcommand)]
    Eval(eval::EvalCmd),
    /// Environment tools: the conformance check of an env (`env check`).
    #[command(subcommand)]
    Env(env::EnvCmd),
    /// Export traces for other tools.
    #[command(subcommand)]
    Export(export::ExportCmd),
    /// One self-contained HTML page of results files: the summary with 95 % intervals,
    /// the failure causes, the charts, and a row per episode linking its picture and
    /// animation (drawn from --traces, or copied from --pictures).
    Report(report::ReportArgs),
    /// Serve the builtin simulated world over the environment protocol on stdin/stdout
    /// (docs/env-protocol.md), for `run --sim exec:"histnav sim-server"`.
    SimServer(sim_server::SimServerArgs),
}

pub struct CliError {
    pub code: u8,
    pub error: anyhow::Error,
}

impl CliError {
    /// Bad arguments or unreadable input: exit code 2.
    pub fn usage(e: impl Into<anyhow::Error>) -> Self {
        CliError { code: 2, error: e.into() }
    }
    /// Anything that went wrong while working: exit code 1.
    pub fn failure(e: impl Into<anyhow::Error>) -> Self {
        CliError { code: 1, error: e.into() }
    }
}

/// An exit status that is an answer, not an error (`diff` found differences): nothing is
/// printed as "error:".
#[derive(Debug)]
pub struct Quiet;

impl std::fmt::Display for Quiet {
    fn fmt(&self, _: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        Ok(())
    }
}

impl std::error::Error for Quiet {}

impl CliError {
    /// Exit with `code`, printing nothing more.
    pub fn quiet(code: u8) -> Self {
        CliError { code, error: anyhow::Error::new(Quiet) }
    }
}

pub type CliResult = Result<(), CliError>;

pub fn dispatch(cli: Cli, matches: &clap::ArgMatches) -> CliResult {
    match cli.cmd {
        Command::Run(a) => run::run(a, matches.subcommand_matches("run").unwrap_or(matches)),
        Command::SimServer(a) => sim_server::run(a),
        Command::Episodes { spec, max_episode_file_bytes } => {
            let set = histnav::eval::episodes::EpisodeSet::from_arg_capped(&spec, max_episode_file_bytes.0).map_err(CliError::usage)?;
            println!("{}", serde_json::to_string_pretty(&set).map_err(CliError::failure)?);
            Ok(())
        }
        Command::RenderScene(a) => render_scene::run(a),
        Command::Parse(c) => parse::run(c),
        Command::History(c) => history::run(c),
        Command::Replay(a) => replay::run(a),
        Command::Inspect(a) => inspect::run(a),
        Command::Diff(a) => inspect::run_diff(a),
        Command::Eval(c) => eval::run(c),
        Command::Report(a) => report::run(a),
        Command::Export(c) => export::run(c),
        Command::Env(c) => env::run(c),
    }
}

/// An error and its causes in one line, each cause once: the library's errors already
/// name their source in their own message, so a cause whose text is there is not repeated.
pub fn describe(e: &anyhow::Error) -> String {
    let mut out = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !out.contains(&c) {
            out.push_str(": ");
            out.push_str(&c);
        }
    }
    out
}

/// A path as the file system resolves it, whether or not the file is there yet (its
/// directory resolved, its name kept).
pub fn resolved(path: &std::path::Path) -> Option<PathBuf> {
    if let Ok(p) = std::fs::canonicalize(path) {
        return Some(p);
    }
    let name = path.file_name()?;
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."));
    std::fs::canonicalize(dir).ok().map(|d| d.join(name))
}

/// Refuses an output (given as `flag`) that is, by its resolved path, one of `inputs`:
/// writing it would destroy what the command reads.
pub fn refuse_overwriting_inputs(out: &std::path::Path, flag: &str, inputs: &[PathBuf]) -> Result<(), CliError> {
    let Some(o) = resolved(out) else { return Ok(()) };
    for i in inputs {
        if resolved(i).is_some_and(|i| i == o) {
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
    std::io::stdin().take(cap + 1).read_to_end(&mut bytes).map_err(|e| CliError::usage(anyhow::anyhow!("cannot read stdin: {e}")))?;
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
