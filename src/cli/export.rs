//! `histnav export`: traces for other tools (Foxglove and Lichtblick).

use super::{CliError, CliResult};
use clap::Subcommand;
use std::path::PathBuf;

#[derive(Subcommand, Debug)]
pub enum ExportCmd {
    /// Replay each trace (no model is called) into `<id>.<policy>.foxglove.mcap` in --out:
    /// camera images, depth, detections, pose and path, obstacle and value maps,
    /// frontiers and the chosen one, the VLM prompts and replies, in Foxglove's
    /// well-known schemas (JSON), 0.5 s per step.
    Foxglove {
        /// Trace files or directories of them (*.mcap).
        #[arg(required = true)]
        traces: Vec<PathBuf>,
        /// The directory the exports are written into (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Maps, path and frontiers every N steps (and at the last step), 1–500.
        #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=500))]
        map_stride: u32,
        /// Worker threads, 1–1024.
        #[arg(long, default_value_t = super::args::default_threads(), value_parser = super::args::parse_threads)]
        threads: usize,
    },
}

pub fn main(cmd: ExportCmd) -> CliResult {
    match cmd {
        ExportCmd::Foxglove { traces, out, map_stride, threads } => {
            let files = super::args::trace_files(&traces)?;
            std::fs::create_dir_all(&out).map_err(|e| CliError::usage(anyhow::anyhow!("cannot create --out {}: {e}", out.display())))?;
            let opts = histnav::viz::foxglove::ExportOptions { map_stride, start_ns: None };
            let done = histnav::run::queue::each_trace(&files, threads, threads, |_, t| {
                let t = t.map_err(|e| e.to_string())?;
                histnav::viz::foxglove::export_trace(&t, &out, &opts).map_err(|e| e.to_string())
            });
            let mut failed = 0;
            for (i, d) in done.into_iter().enumerate() {
                match d.unwrap_or_else(|| Err(format!("{}: not exported (a worker failed)", files[i].display()))) {
                    Ok(e) => eprintln!("wrote {} ({} steps, {} messages)", e.path.display(), e.steps, e.messages),
                    Err(e) => {
                        eprintln!("error: {e}");
                        failed += 1;
                    }
                }
            }
            if failed > 0 {
                return Err(CliError::usage(anyhow::anyhow!("{failed} of {} traces could not be exported (see above)", files.len())));
            }
            Ok(())
        }
    }
}
