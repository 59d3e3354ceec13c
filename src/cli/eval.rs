//! `histnav eval`: merge shards, compare runs in a table, plot them.

use super::args::{parse_bytes, ByteSize};
use super::{CliError, CliResult};
use clap::Subcommand;
use histnav::eval::results::RunResults;
use histnav::eval::shard_results::merge;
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
        /// Where the merged results JSON goes (not one of the shard files).
        #[arg(long)]
        out: PathBuf,
        /// The largest results file read.
        #[arg(long, default_value_t = ByteSize(histnav::eval::results_file::MAX_RESULTS_FILE_BYTES), value_parser = parse_bytes)]
        max_results_file_bytes: ByteSize,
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
        /// The largest results file read.
        #[arg(long, default_value_t = ByteSize(histnav::eval::results_file::MAX_RESULTS_FILE_BYTES), value_parser = parse_bytes)]
        max_results_file_bytes: ByteSize,
    },
    /// PNG charts: SR/SPL per run with error bars (`metrics.png`) and success rate vs
    /// geodesic start distance (`distance.png`), written into --out DIR.
    Plot {
        /// Results files of `histnav run` (one per policy).
        files: Vec<PathBuf>,
        /// The directory the charts are written into (metrics and distance, each as SVG and PNG).
        #[arg(long, default_value = "plots")]
        out: PathBuf,
        /// The largest results file read.
        #[arg(long, default_value_t = ByteSize(histnav::eval::results_file::MAX_RESULTS_FILE_BYTES), value_parser = parse_bytes)]
        max_results_file_bytes: ByteSize,
    },
}

/// Results files of `histnav run` (a shard file's results are read too), each checked
/// (sealed, a results file, at most `cap` bytes).
pub(super) fn load_runs(files: &[PathBuf], cap: u64) -> Result<Vec<(String, RunResults)>, CliError> {
    if files.is_empty() {
        return Err(CliError::usage(anyhow::anyhow!("give one or more results files")));
    }
    let mut runs = Vec::new();
    for f in files {
        let r = histnav::eval::results_file::read(f, cap).map_err(CliError::usage)?.into_results();
        runs.push((f.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_default(), r));
    }
    Ok(runs)
}

pub fn main(cmd: EvalCmd) -> CliResult {
    match cmd {
        EvalCmd::Merge { files, out, max_results_file_bytes } => {
            use histnav::eval::results_file::{read, write, ResultsFile};
            super::args::refuse_overwriting_inputs(&out, "--out", &files)?;
            let mut shards = Vec::new();
            for f in &files {
                match read(f, max_results_file_bytes.0).map_err(CliError::usage)? {
                    ResultsFile::Shard(s) => shards.push((f.display().to_string(), s)),
                    ResultsFile::Run(_) => {
                        return Err(CliError::usage(histnav::eval::shard_results::MergeError::NotAShard(
                            f.display().to_string(),
                            "it is a whole run's results".into(),
                        )))
                    }
                }
            }
            let merged = merge(&shards).map_err(CliError::usage)?;
            write(&out, &ResultsFile::Run(merged.clone())).map_err(CliError::failure)?;
            eprintln!("merged {} shards ({} episodes) into {}", shards.len(), merged.episodes.len(), out.display());
            Ok(())
        }
        EvalCmd::Table { files, csv, causes, max_results_file_bytes } => {
            let runs = load_runs(&files, max_results_file_bytes.0)?;
            let refs: Vec<(String, &RunResults)> = runs.iter().map(|(n, r)| (n.clone(), r)).collect();
            if causes {
                print!("{}", failure_table(&refs, csv));
            } else if csv {
                print!("{}", comparison_table(&refs, true));
            } else {
                print!(
                    "{}{}\n{}{}",
                    comparison_table(&refs, false),
                    histnav::eval::table::paired_table(&refs),
                    failure_table(&refs, false),
                    histnav::eval::table::unparseable_summary(&refs)
                );
            }
            Ok(())
        }
        EvalCmd::Plot { files, out, max_results_file_bytes } => {
            let runs = load_runs(&files, max_results_file_bytes.0)?;
            let refs: Vec<(String, &RunResults)> = runs.iter().map(|(n, r)| (n.clone(), r)).collect();
            std::fs::create_dir_all(&out).map_err(|e| CliError::usage(anyhow::anyhow!("cannot create {}: {e}", out.display())))?;
            for (name, chart) in
                [("metrics", histnav::viz::plot::metrics_chart(&refs)), ("distance", histnav::viz::plot::distance_chart(&refs))]
            {
                let (svg, png) = (out.join(format!("{name}.svg")), out.join(format!("{name}.png")));
                std::fs::write(&svg, chart.to_svg())
                    .map_err(|e| CliError::failure(anyhow::anyhow!("cannot write {}: {e}", svg.display())))?;
                chart.to_canvas().save_png(&png).map_err(|e| CliError::failure(anyhow::anyhow!("cannot write {}: {e}", png.display())))?;
                eprintln!("wrote {} and {}", svg.display(), png.display());
            }
            Ok(())
        }
    }
}
