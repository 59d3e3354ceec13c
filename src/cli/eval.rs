//! `histnav eval`: merge shards, compare runs in a table, plot them.

use super::{CliError, CliResult};
use clap::Subcommand;
use histnav::eval::results::RunResults;
use histnav::eval::shard::{merge, ShardResults};
use histnav::eval::table::{comparison_table, failure_table};
use std::path::PathBuf;

#[derive(Subcommand, Debug)]
pub enum EvalCmd {
    /// Merge `run --shard I/N` results into exactly what the unsharded run writes.
    ///
    /// Slurm: `sbatch --wait scripts/shards.sbatch` runs
    /// `histnav run … --shard $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT --out r.$SLURM_ARRAY_TASK_ID.json`
    /// in every array task, and afterwards `histnav eval merge r.*.json --out results.json`
    /// (one policy at a time: `r.*.full.json` for `--policy full,fbe`).
    Merge {
        /// The shard results files (`run --shard I/N --out …`), every shard once.
        files: Vec<PathBuf>,
        /// Where the merged results JSON goes.
        #[arg(long)]
        out: PathBuf,
    },
    /// Policies side by side: SR, SPL (with 95 % bootstrap intervals), SoftSPL, DTG, per
    /// category, then the failure causes (count and share per policy, docs/metrics.md);
    /// Markdown, or CSV with --csv (the metrics only; the causes with --causes).
    Table {
        /// Results files of `histnav run` (one per policy), compared on their episodes.
        files: Vec<PathBuf>,
        /// CSV instead of Markdown.
        #[arg(long)]
        csv: bool,
        /// Only the failure-cause table.
        #[arg(long)]
        causes: bool,
    },
    /// PNG charts: SR/SPL per run with error bars (`metrics.png`) and success rate vs
    /// geodesic start distance (`distance.png`), written into --out DIR.
    Plot {
        /// Results files of `histnav run` (one per policy).
        files: Vec<PathBuf>,
        /// The directory the PNGs are written into.
        #[arg(long, default_value = "plots")]
        out: PathBuf,
    },
}

/// Results files of `histnav run` (a shard file's results are read too).
pub(super) fn load_runs(files: &[PathBuf]) -> Result<Vec<(String, RunResults)>, CliError> {
    if files.is_empty() {
        return Err(CliError::usage(anyhow::anyhow!("give one or more results files")));
    }
    let mut runs = Vec::new();
    for f in files {
        let v = read(f)?;
        let r: RunResults = serde_json::from_value(v.get("results").cloned().unwrap_or(v))
            .map_err(|e| CliError::usage(anyhow::anyhow!("{} is not a results file of `histnav run`: {e}", f.display())))?;
        runs.push((f.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_default(), r));
    }
    Ok(runs)
}

fn read(path: &PathBuf) -> Result<serde_json::Value, CliError> {
    let text = std::fs::read_to_string(path).map_err(|e| CliError::usage(anyhow::anyhow!("cannot read {}: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| CliError::usage(anyhow::anyhow!("{} is not JSON: {e}", path.display())))
}

pub fn run(cmd: EvalCmd) -> CliResult {
    match cmd {
        EvalCmd::Merge { files, out } => {
            let mut shards = Vec::new();
            for f in &files {
                let v = read(f)?;
                let s: ShardResults = serde_json::from_value(v)
                    .map_err(|e| CliError::usage(histnav::eval::shard::MergeError::NotAShard(f.display().to_string(), e.to_string())))?;
                shards.push((f.display().to_string(), s));
            }
            let merged = merge(&shards).map_err(CliError::usage)?;
            let json = serde_json::to_string_pretty(&merged).map_err(CliError::failure)?;
            std::fs::write(&out, json + "\n").map_err(|e| CliError::failure(anyhow::anyhow!("cannot write {}: {e}", out.display())))?;
            eprintln!("merged {} shards ({} episodes) into {}", shards.len(), merged.episodes.len(), out.display());
            Ok(())
        }
        EvalCmd::Table { files, csv, causes } => {
            let runs = load_runs(&files)?;
            let refs: Vec<(String, &RunResults)> = runs.iter().map(|(n, r)| (n.clone(), r)).collect();
            if causes {
                print!("{}", failure_table(&refs, csv));
            } else if csv {
                print!("{}", comparison_table(&refs, true));
            } else {
                print!("{}\n{}", comparison_table(&refs, false), failure_table(&refs, false));
            }
            Ok(())
        }
        EvalCmd::Plot { files, out } => {
            let runs = load_runs(&files)?;
            let refs: Vec<(String, &RunResults)> = runs.iter().map(|(n, r)| (n.clone(), r)).collect();
            std::fs::create_dir_all(&out).map_err(|e| CliError::usage(anyhow::anyhow!("cannot create {}: {e}", out.display())))?;
            for (name, canvas) in
                [("metrics.png", histnav::viz::plot::metrics_chart(&refs)), ("distance.png", histnav::viz::plot::distance_chart(&refs))]
            {
                let p = out.join(name);
                canvas.save_png(&p).map_err(|e| CliError::failure(anyhow::anyhow!("cannot write {}: {e}", p.display())))?;
                eprintln!("wrote {}", p.display());
            }
            Ok(())
        }
    }
}
