//! Argument parsing and dispatch. Usage and input errors exit with 2, failures with 1.

mod eval;
mod history;
mod inspect;
mod parse;
mod render_scene;
mod replay;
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

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run an episode set with one or more policies; print the results table, write JSON.
    Run(run::RunArgs),
    /// Print an episode set (builtin:N@SEED or a JSON file) as JSON.
    Episodes {
        /// builtin:N@SEED or a path to an episode JSON file.
        spec: String,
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
        Command::Episodes { spec } => {
            let set = histnav::eval::episodes::EpisodeSet::from_arg(&spec).map_err(CliError::usage)?;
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

/// The most bytes a verb reads from its standard input (a reply, a list of actions).
pub const MAX_STDIN_BYTES: u64 = 1 << 20;

/// Standard input, at most [`MAX_STDIN_BYTES`] (more is a usage error, not a memory hog).
pub fn read_stdin() -> Result<Vec<u8>, CliError> {
    use std::io::Read;
    let mut bytes = Vec::new();
    std::io::stdin()
        .take(MAX_STDIN_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| CliError::usage(anyhow::anyhow!("cannot read stdin: {e}")))?;
    if bytes.len() as u64 > MAX_STDIN_BYTES {
        return Err(CliError::usage(anyhow::anyhow!("stdin holds more than {} MB: give one reply or one list", MAX_STDIN_BYTES >> 20)));
    }
    Ok(bytes)
}
