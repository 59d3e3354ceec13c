//! `histnav history check`: the action-history fallback (paper §II-C) on a list of actions.

use super::{CliError, CliResult};
use clap::Subcommand;
use histnav::core::history::{check, ActionRecord, ActionRecordInput};

#[derive(Subcommand, Debug)]
pub enum HistoryCmd {
    /// Read a JSON array of actions (oldest first) on stdin; print the oscillation check.
    ///
    /// Items are "move_forward" | "turn_left" | "turn_right" or
    /// {"action": ..., "collided": bool}. Output: {"oscillating", "fallback", "reason"}.
    Check(super::args::StdinArgs),
}

pub fn main(cmd: HistoryCmd) -> CliResult {
    let HistoryCmd::Check(s) = cmd;
    let text = String::from_utf8(super::args::read_stdin(s.max_stdin_bytes.0)?)
        .map_err(|_| CliError::usage(anyhow::anyhow!("stdin is not UTF-8 text")))?;
    let items: Vec<ActionRecordInput> = serde_json::from_str(&text).map_err(|e| {
        CliError::usage(anyhow::anyhow!(
            "stdin is not a JSON array of actions (\"move_forward\", \"turn_left\", \"turn_right\" or {{\"action\": ..., \"collided\": bool}}): {e}"
        ))
    })?;
    let records: Vec<ActionRecord> = items.into_iter().map(Into::into).collect();
    if records.iter().any(|r| r.action == histnav::Action::Stop) {
        return Err(CliError::usage(anyhow::anyhow!("`stop` ends an episode and cannot appear in an action history")));
    }
    println!("{}", serde_json::to_string(&check(&records)).map_err(CliError::failure)?);
    Ok(())
}
