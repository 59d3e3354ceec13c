//! `histnav replay`: re-runs the current code against recorded traces (or fills them),
//! prints the results table and any divergence report; exit 1 on a divergence, 2 on an
//! unreadable trace.

use super::{CliError, CliResult};
use clap::{Args, ValueEnum};
use histnav::core::prompt::Prompts;
use histnav::eval::config::VlmSpec;
use histnav::eval::metrics::summarize;
use histnav::eval::results::metrics_of;
use histnav::eval::table::results_table;
use histnav::run::replay::{fill_trace, replay_trace, results_by_policy, ReplayOutcome};
use histnav::run::{read_trace, Trace};
use std::path::{Path, PathBuf};
use std::sync::Arc;

#[derive(Copy, Clone, Debug, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    /// Never call a live oracle; a request the trace lacks is a divergence (exit 1).
    Replay,
    /// Serve what the trace holds, call the live oracles only for misses (the VLM the
    /// trace was recorded with, or --vlm), and write a new trace with both into --out.
    Fill,
}

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// Trace files or directories of them (*.mcap).
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// Print JSON ({"episodes","summary","divergences"}) instead of the table.
    #[arg(long)]
    pub json: bool,
    #[arg(long, value_enum, default_value_t = Mode::Replay)]
    pub mode: Mode,
    /// Where fill mode writes its new traces.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replay with these prompt templates instead of the recorded ones.
    #[arg(long)]
    pub prompts: Option<PathBuf>,
    /// Fill mode: where the VLM answers the requests the trace lacks.
    #[command(flatten)]
    pub server: super::run::VlmServerArgs,
    /// Worker threads (episodes replay in parallel; output does not depend on this).
    #[arg(long, default_value_t = std::thread::available_parallelism().map_or(1, |n| n.get()))]
    pub threads: usize,
}

pub fn run(a: ReplayArgs) -> CliResult {
    let files = super::trace_files(&a.paths)?;
    let prompts = match &a.prompts {
        Some(dir) => Some(Arc::new(histnav::run::prompts::load(dir).map_err(CliError::usage)?)),
        None => None,
    };
    if a.mode == Mode::Fill && a.out.is_none() {
        return Err(CliError::usage(anyhow::anyhow!("--mode fill writes new traces: give --out DIR")));
    }
    if a.mode == Mode::Replay && (a.server.vlm.is_some() || a.server.vlm_model.is_some()) {
        return Err(CliError::usage(anyhow::anyhow!("--vlm and --vlm-model are for --mode fill: replay never calls a live VLM")));
    }
    // None: each trace's own VLM; Some(spec): this one for every trace.
    let vlm_override = match &a.server.vlm {
        None => None,
        Some(_) => Some(match a.server.http()? {
            Some(h) => VlmSpec::Http(h),
            None => VlmSpec::Simulated(Default::default()),
        }),
    };
    let out = a.out.as_deref();
    let sizes: Vec<u64> = files.iter().map(|f| std::fs::metadata(f).map(|m| m.len()).unwrap_or(0)).collect();
    let outcomes = histnav::run::queue::largest_first(&sizes, a.threads, |i| {
        let f = &files[i];
        let t = read_trace(f).map_err(|e| e.to_string())?;
        match (a.mode, out) {
            (Mode::Fill, Some(out)) => fill(&t, prompts.clone(), vlm_override.as_ref(), out, f),
            _ => replay_trace(&t, prompts.clone()).map_err(|e| e.to_string()),
        }
    });
    let outcomes = outcomes
        .into_iter()
        .enumerate()
        .map(|(i, o)| o.unwrap_or_else(|| Err(format!("{}: not replayed (a worker failed)", files[i].display()))));
    let mut unreadable = false;
    let mut good = Vec::new();
    for o in outcomes {
        match o {
            Ok(o) => good.push(o),
            Err(e) => {
                eprintln!("error: {e}");
                unreadable = true;
            }
        }
    }
    let divergences: Vec<_> = good.iter().filter_map(|o| o.divergence.clone()).collect();
    let results: Vec<_> = good.iter().filter_map(|o| o.result.clone()).collect();
    let items: Vec<_> = results.iter().map(|r| (r.target, metrics_of(r))).collect();
    let summary = summarize(&items);
    if a.json {
        let episodes: Vec<serde_json::Value> = good
            .iter()
            .map(|o| {
                let r = o.result.as_ref();
                serde_json::json!({
                    "id": o.id, "policy": o.policy, "steps": o.steps, "final_hash": o.final_hash,
                    "recorded_hash": o.recorded_hash, "reproduced": o.reproduced,
                    "success": r.map(|r| r.success), "spl": r.map(|r| r.spl), "soft_spl": r.map(|r| r.soft_spl),
                    "distance_to_goal": r.map(|r| r.distance_to_goal), "path_length": r.map(|r| r.path_length),
                    "target": r.map(|r| r.target),
                })
            })
            .collect();
        let v = serde_json::json!({"episodes": episodes, "summary": summary, "divergences": divergences});
        println!("{}", serde_json::to_string_pretty(&v).map_err(CliError::failure)?);
    } else {
        // The same table as `run`, one block per policy.
        let runs = results_by_policy(&good);
        if !runs.is_empty() {
            print!("{}", results_table(&runs.iter().collect::<Vec<_>>()));
        }
        let ok = good.iter().filter(|o| o.reproduced).count();
        println!("\nreplayed {} traces: {ok} reproduced bit-exactly, {} diverged", good.len(), divergences.len());
        for d in &divergences {
            print!("\n{d}");
        }
    }
    if unreadable {
        return Err(CliError::usage(anyhow::anyhow!("some traces could not be replayed (see above)")));
    }
    if !divergences.is_empty() {
        return Err(CliError {
            code: 1,
            error: anyhow::anyhow!("{} of {} episodes diverged from their traces", divergences.len(), good.len()),
        });
    }
    Ok(())
}

fn fill(t: &Trace, prompts: Option<Arc<Prompts>>, vlm: Option<&VlmSpec>, out: &Path, file: &Path) -> Result<ReplayOutcome, String> {
    if !t.header.config.is_builtin() {
        return Err(format!("{}: fill mode needs the live oracles this trace was recorded with ({})", t.path, t.header.config.sim));
    }
    let dest = out.join(file.file_name().unwrap_or_default());
    if dest.exists() && std::fs::canonicalize(&dest).ok() == std::fs::canonicalize(file).ok() {
        return Err(format!("{}: --out would overwrite the trace being filled; give another directory", t.path));
    }
    let (outcome, misses) = fill_trace(t, prompts, vlm, &dest).map_err(|e| e.to_string())?;
    eprintln!("{}: {misses} requests answered live, the rest from the trace → {}", t.path, dest.display());
    Ok(outcome)
}
