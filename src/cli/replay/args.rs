//! `histnav replay`'s arguments.

use clap::{Args, ValueEnum};
use std::path::PathBuf;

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
    /// Print JSON ({"episodes","summary","divergences","review"}) instead of the table.
    #[arg(long)]
    pub json: bool,
    #[arg(long, value_enum, default_value_t = Mode::Replay)]
    pub mode: Mode,
    /// Where fill mode writes its new traces.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Today's prompt templates from DIR (action_scores.txt, verify.txt) instead of the
    /// binary's (or the directory the trace was recorded with).
    #[arg(long)]
    pub prompts: Option<PathBuf>,
    /// The largest prompt template read from --prompts.
    #[arg(long, default_value_t = super::super::args::ByteSize(histnav::run::prompts::MAX_TEMPLATE_BYTES), value_parser = super::super::args::parse_bytes)]
    pub max_template_bytes: super::super::args::ByteSize,
    /// Replay with the configuration and prompts the trace recorded (auditing an old
    /// trace), not with today's defaults and prompts.
    #[arg(long)]
    pub as_recorded: bool,
    /// Continue diverged episodes recorded with live oracles against those oracles (a
    /// live VLM server must be up; the key comes from HISTNAV_API_KEY). Without it, only
    /// episodes recorded with simulated oracles are continued.
    #[arg(long)]
    pub continue_live: bool,
    /// Fill mode: fill a partial trace too (its recorded answers serve the steps it holds;
    /// the rest of the episode is asked of the oracles). Without it a partial trace is
    /// refused.
    #[arg(long)]
    pub fill_partial: bool,
    /// Fill mode: where the VLM answers the requests the trace lacks.
    #[command(flatten)]
    pub server: super::super::args::VlmServerArgs,
    /// Draw each replayed episode into DIR (`<id>.<policy>.png`: the agent's maps over the
    /// house, path, start and stop, legend, value-map colour scale, outcome and failure
    /// cause), from the trace alone: nothing is re-run, so live recordings draw too.
    #[arg(long, value_name = "DIR")]
    pub render: Option<PathBuf>,
    /// With --render: also an animated GIF per episode (`<id>.<policy>.gif`: the RGB frame
    /// with the pursued detection beside the top-down map of that step).
    #[arg(long, requires = "render")]
    pub animate: bool,
    /// With --animate: every N-th step is a frame (the last step always is), 1–500.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=500), requires = "animate")]
    pub animate_stride: u32,
    /// Worker threads, 1–1024 (episodes replay in parallel; output does not depend on this).
    #[arg(long, default_value_t = super::super::args::default_threads(), value_parser = super::super::args::parse_threads)]
    pub threads: usize,
}
