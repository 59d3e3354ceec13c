//! Argument parsing and dispatch. Usage and input errors exit with 2, failures with 1.

mod args;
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

use args::{parse_bytes, ByteSize};
use clap::{Parser, Subcommand};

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

/// Runs the verb: each verb file's `main` parses nothing more, calls the library and prints.
pub fn dispatch(cli: Cli, matches: &clap::ArgMatches) -> CliResult {
    match cli.cmd {
        Command::Run(a) => run::main(a, matches.subcommand_matches("run").unwrap_or(matches)),
        Command::SimServer(a) => sim_server::main(a),
        Command::Episodes { spec, max_episode_file_bytes } => {
            let set = histnav::eval::episodes::EpisodeSet::from_arg_capped(&spec, max_episode_file_bytes.0).map_err(CliError::usage)?;
            println!("{}", serde_json::to_string_pretty(&set).map_err(CliError::failure)?);
            Ok(())
        }
        Command::RenderScene(a) => render_scene::main(a),
        Command::Parse(c) => parse::main(c),
        Command::History(c) => history::main(c),
        Command::Replay(a) => replay::main(a),
        Command::Inspect(a) => inspect::main(a),
        Command::Diff(a) => inspect::main_diff(a),
        Command::Eval(c) => eval::main(c),
        Command::Report(a) => report::main(a),
        Command::Export(c) => export::main(c),
        Command::Env(c) => env::main(c),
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
