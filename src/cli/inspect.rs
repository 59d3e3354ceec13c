//! `histnav inspect` (what a trace holds, every blob checked; `--recover`) and
//! `histnav diff` (the first step where two traces differ).

use super::{CliError, CliResult};
use clap::Args;
use histnav::run::read_trace_verified;
use histnav::trace::inspect::{diff, recover, render_diff, render_report, report};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct InspectArgs {
    /// Trace files or directories.
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// Write what a damaged or unfinished trace still holds into a new valid file: every
    /// step up to the first that lost something a replay needs (a damaged chunk costs only
    /// what it held), and a readable footer's result.
    #[arg(long, value_name = "OUT")]
    pub recover: Option<PathBuf>,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn main(a: InspectArgs) -> CliResult {
    let files = super::args::trace_files(&a.paths)?;
    if a.recover.is_some() && files.len() != 1 {
        return Err(CliError::usage(anyhow::anyhow!("--recover takes exactly one trace")));
    }
    if let Some(out) = &a.recover {
        // The copy never replaces what it is made from (a symlink to it included).
        let same = |x: &std::path::Path, y: &std::path::Path| {
            std::fs::canonicalize(x).ok().zip(std::fs::canonicalize(y).ok()).is_some_and(|(x, y)| x == y)
        };
        if files.iter().any(|f| same(f, out)) {
            return Err(CliError::usage(anyhow::anyhow!("--recover {} is the trace being read: give another file", out.display())));
        }
    }
    let (mut bad, mut incomplete) = (false, false);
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
        incomplete |= t.incompleteness().is_some();
        let r = report(&t);
        if a.json {
            println!("{}", serde_json::to_string_pretty(&r).map_err(CliError::failure)?);
        } else {
            print!("{}", render_report(&r));
        }
        if let Some(out) = &a.recover {
            // Read again, on past damaged chunks: each costs only what it held.
            let s = histnav::run::read_trace_with(f, histnav::trace::reader::ReadOptions::salvage()).map_err(CliError::failure)?;
            let r = recover(&s, out).map_err(CliError::failure)?;
            let of = r.of.map(|n| format!(" of {n}")).unwrap_or_default();
            eprintln!("recovered {}{of} steps into {} (marked incomplete)", r.steps, out.display());
            if let Some(sv) = &s.salvage {
                if sv.damaged_chunks > 0 {
                    eprintln!("  {} of {} chunks damaged; every other chunk was read", sv.damaged_chunks, sv.chunks);
                }
            }
            if let Some(why) = &r.stopped {
                eprintln!("  the copy ends there: {why}");
            }
            if r.semantic_left_out > 0 {
                eprintln!("  {} semantic frames were lost and are left out (a replay does not read them)", r.semantic_left_out);
            }
            if r.result_kept {
                eprintln!("  the footer's result is kept");
            }
        }
    }
    if bad {
        return Err(CliError::usage(anyhow::anyhow!("some traces could not be read")));
    }
    // Exit 2 for a damaged or partial trace (the report above says which and why).
    if incomplete {
        return Err(CliError::quiet(2));
    }
    Ok(())
}

#[derive(Args, Debug)]
pub struct DiffArgs {
    /// A trace, or a directory of traces (paired with B's by file name).
    pub a: PathBuf,
    /// A trace, or a directory of traces.
    pub b: PathBuf,
    /// Print JSON ({"pairs": [{"a","b","step","rows"}], "only_in_a", "only_in_b"}).
    #[arg(long)]
    pub json: bool,
}

/// The traces of a directory by file name.
fn by_name(dir: &std::path::Path) -> Result<std::collections::BTreeMap<String, PathBuf>, CliError> {
    Ok(super::args::trace_files(&[dir.to_path_buf()])?
        .into_iter()
        .map(|p| (p.file_name().unwrap_or_default().to_string_lossy().to_string(), p))
        .collect())
}

pub fn main_diff(a: DiffArgs) -> CliResult {
    let (pairs, only_a, only_b) = match (a.a.is_dir(), a.b.is_dir()) {
        (true, true) => {
            let (x, y) = (by_name(&a.a)?, by_name(&a.b)?);
            let pairs: Vec<(PathBuf, PathBuf)> = x.iter().filter_map(|(n, p)| y.get(n).map(|q| (p.clone(), q.clone()))).collect();
            let only_a: Vec<String> = x.keys().filter(|n| !y.contains_key(*n)).cloned().collect();
            let only_b: Vec<String> = y.keys().filter(|n| !x.contains_key(*n)).cloned().collect();
            (pairs, only_a, only_b)
        }
        (false, false) => (vec![(a.a.clone(), a.b.clone())], Vec::new(), Vec::new()),
        _ => return Err(CliError::usage(anyhow::anyhow!("give two trace files or two directories of traces"))),
    };
    let mut differ = !only_a.is_empty() || !only_b.is_empty();
    let mut json_pairs = Vec::new();
    for (x, y) in &pairs {
        // As inspect reads them (every blob hashed): a damaged or partial trace is refused,
        // never compared as if what could be read were the whole of it.
        let whole = |p: &PathBuf| -> Result<histnav::run::Trace, CliError> {
            let t = read_trace_verified(p).map_err(CliError::usage)?;
            match t.incompleteness() {
                Some(why) => Err(CliError::usage(anyhow::anyhow!("{}: {why}; diff compares whole traces", p.display()))),
                None => Ok(t),
            }
        };
        let (tx, ty) = (whole(x)?, whole(y)?);
        let d = diff(&tx, &ty);
        differ |= d.is_some();
        if a.json {
            json_pairs.push(
                serde_json::json!({"a": x, "b": y, "step": d.as_ref().and_then(|d| d.step), "rows": d.as_ref().map(|d| d.rows.clone())}),
            );
        } else if pairs.len() == 1 || d.is_some() {
            print!("{}", render_diff(&x.display().to_string(), &y.display().to_string(), &d));
        }
    }
    if a.json {
        let v = serde_json::json!({"pairs": json_pairs, "only_in_a": only_a, "only_in_b": only_b});
        println!("{}", serde_json::to_string_pretty(&v).map_err(CliError::failure)?);
    } else if pairs.len() != 1 || !only_a.is_empty() || !only_b.is_empty() {
        for n in &only_a {
            println!("only in {}: {n}", a.a.display());
        }
        for n in &only_b {
            println!("only in {}: {n}", a.b.display());
        }
        println!("{} pairs compared by file name (differing pairs shown above)", pairs.len());
    }
    if differ {
        return Err(CliError::quiet(1));
    }
    Ok(())
}
