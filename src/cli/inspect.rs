//! `histnav inspect` (what a trace holds, every blob checked; `--recover`) and
//! `histnav diff` (the first step where two traces differ).

use super::{CliError, CliResult};
use clap::Args;
use histnav::run::{read_trace, read_trace_verified};
use histnav::trace::inspect::{diff, recover, render_diff, render_report, report};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct InspectArgs {
    /// Trace files or directories.
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// Write what a damaged or unfinished trace still holds into a new valid file.
    #[arg(long, value_name = "OUT")]
    pub recover: Option<PathBuf>,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: InspectArgs) -> CliResult {
    let files = super::trace_files(&a.paths)?;
    if a.recover.is_some() && files.len() != 1 {
        return Err(CliError::usage(anyhow::anyhow!("--recover takes exactly one trace")));
    }
    let mut bad = false;
    for f in &files {
        // Inspecting checks everything: every blob, frames included, against its id.
        let t = match read_trace_verified(f) {
            Ok(t) => t,
            Err(e) => {
                eprintln!("error: {e}");
                bad = true;
                continue;
            }
        };
        let r = report(&t);
        if a.json {
            println!("{}", serde_json::to_string_pretty(&r).map_err(CliError::failure)?);
        } else {
            print!("{}", render_report(&r));
        }
        if let Some(out) = &a.recover {
            let n = recover(&t, out).map_err(CliError::failure)?;
            eprintln!("recovered {n} complete steps into {} (marked incomplete)", out.display());
        }
    }
    if bad {
        return Err(CliError::usage(anyhow::anyhow!("some traces could not be read")));
    }
    Ok(())
}

#[derive(Args, Debug)]
pub struct DiffArgs {
    pub a: PathBuf,
    pub b: PathBuf,
}

pub fn run_diff(a: DiffArgs) -> CliResult {
    let ta = read_trace(&a.a).map_err(CliError::usage)?;
    let tb = read_trace(&a.b).map_err(CliError::usage)?;
    let d = diff(&ta, &tb);
    print!("{}", render_diff(&a.a.display().to_string(), &a.b.display().to_string(), &d));
    if d.is_some() {
        return Err(CliError { code: 1, error: anyhow::anyhow!("the traces differ") });
    }
    Ok(())
}
