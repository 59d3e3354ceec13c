//! `histnav parse scores|verify`: one VLM reply from stdin through the reply parser.

use super::{CliError, CliResult};
use clap::Subcommand;
use histnav::oracle::vlm::parse::{parse_scores, parse_verify};

#[derive(Subcommand, Debug)]
pub enum ParseCmd {
    /// An action-score reply → {"status","scores","warnings"}.
    Scores(super::args::StdinArgs),
    /// A verification reply → {"answer": true|false|null}.
    Verify(super::args::StdinArgs),
}

pub fn main(cmd: ParseCmd) -> CliResult {
    let (ParseCmd::Scores(s) | ParseCmd::Verify(s)) = &cmd;
    let bytes = super::args::read_stdin(s.max_stdin_bytes.0)?;
    // Replies are text; invalid UTF-8 is read lossily rather than refused.
    let text = String::from_utf8_lossy(&bytes);
    let line = match cmd {
        ParseCmd::Scores(_) => serde_json::to_string(&parse_scores(&text)),
        ParseCmd::Verify(_) => serde_json::to_string(&parse_verify(&text)),
    }
    .map_err(CliError::failure)?;
    println!("{line}");
    Ok(())
}
