//! `histnav replay`: re-runs the current code against recorded traces (or fills them),
//! prints the results table and any divergence report; exit 1 on a divergence, 2 on an
//! unreadable trace.

use super::{CliError, CliResult};
use clap::{Args, ValueEnum};
use histnav::eval::config::VlmSpec;
use histnav::eval::metrics::summarize;
use histnav::eval::results::metrics_of;
use histnav::eval::table::results_table;
use histnav::run::replay::{fill_trace, results_by_policy, review_trace, Basis, ReplayOutcome, Replaying, Review};
use histnav::run::Trace;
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
    #[arg(long, default_value_t = super::args::ByteSize(histnav::run::prompts::MAX_TEMPLATE_BYTES), value_parser = super::args::parse_bytes)]
    pub max_template_bytes: super::args::ByteSize,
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
    pub server: super::args::VlmServerArgs,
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
    #[arg(long, default_value_t = super::args::default_threads(), value_parser = super::args::parse_threads)]
    pub threads: usize,
}

/// Replay's verdict on one file, or why the file could not be replayed.
// One per trace, moved once into the report: its size does not matter.
#[allow(clippy::large_enum_variant)]
enum Done {
    Reviewed(Box<Review>, Option<Result<histnav::viz::replayed::Rendered, histnav::viz::VizError>>),
    Filled { outcome: ReplayOutcome, misses: histnav::run::replay::Misses },
}

pub fn main(a: ReplayArgs) -> CliResult {
    let files = super::args::trace_files(&a.paths)?;
    if a.prompts.is_none() && !a.as_recorded {
        if let Some(w) = histnav::run::prompts::unbuilt_edits() {
            eprintln!("{w}");
        }
    }
    let prompts = match &a.prompts {
        Some(dir) => Some(Arc::new(histnav::run::prompts::load_capped(dir, a.max_template_bytes.0).map_err(CliError::usage)?)),
        None => None,
    };
    if a.mode == Mode::Fill && a.out.is_none() {
        return Err(CliError::usage(anyhow::anyhow!("--mode fill writes new traces: give --out DIR")));
    }
    if a.mode == Mode::Replay && (a.server.vlm.is_some() || a.server.vlm_model.is_some()) {
        return Err(CliError::usage(anyhow::anyhow!("--vlm and --vlm-model are for --mode fill: replay never calls a live VLM")));
    }
    let how = match (a.as_recorded, &prompts) {
        (true, p) => Replaying::AsRecorded(p.clone()),
        (false, Some(p)) => Replaying::TodayWith(p.clone()),
        (false, None) => Replaying::Today,
    };
    // None: each trace's own VLM; Some(spec): this one for every trace.
    let vlm_override = match &a.server.vlm {
        None => None,
        Some(_) => Some(match a.server.http()? {
            Some(h) => VlmSpec::Http(h),
            None => VlmSpec::Simulated(Default::default()),
        }),
    };
    if let Some(dir) = &a.render {
        if a.mode == Mode::Fill {
            return Err(CliError::usage(anyhow::anyhow!("--render draws replayed episodes: it is not for --mode fill")));
        }
        std::fs::create_dir_all(dir)
            .map_err(|e| CliError::usage(anyhow::anyhow!("cannot create --render directory {}: {e}", dir.display())))?;
    }
    let render_opts = histnav::viz::replayed::RenderOptions { animate: a.animate, stride: a.animate_stride, ..Default::default() };
    let prompts_dir = a.prompts.as_ref().map(|d| d.display().to_string());
    let out = a.out.as_deref();
    // Filling against a live VLM: traces waiting on the server hold no CPU slot, so as many
    // are in progress as requests may be in flight.
    let live = match (&a.mode, &vlm_override) {
        (Mode::Fill, Some(VlmSpec::Http(h))) => Some(h),
        _ => None,
    };
    let in_progress = histnav::run::sched::in_progress(a.threads, live);
    let done = histnav::run::queue::each_trace(&files, a.threads, in_progress, |i, t| {
        let f = &files[i];
        let t = t.map_err(|e| e.to_string())?;
        match (a.mode, out) {
            (Mode::Fill, Some(out)) => {
                if let (Some(why), false) = (t.incompleteness(), a.fill_partial) {
                    return Err(format!("{}: not filled, the trace is partial ({why}); pass --fill-partial to fill it anyway", t.path));
                }
                let (outcome, misses) = fill(&t, &how.basis(&t), vlm_override.as_ref(), prompts_dir.clone(), out, f)?;
                Ok(Done::Filled { outcome, misses })
            }
            _ => {
                let review = review_trace(&t, &how, a.continue_live).map_err(|e| e.to_string())?;
                let rendered = a.render.as_deref().map(|dir| histnav::viz::replayed::render_trace(&t, dir, &render_opts));
                Ok(Done::Reviewed(Box::new(review), rendered))
            }
        }
    });
    let mut unreadable = false;
    let (mut reviews, mut filled, mut unrendered) = (Vec::new(), Vec::new(), 0usize);
    for (i, d) in done.into_iter().enumerate() {
        match d.unwrap_or_else(|| Err(format!("{}: not replayed (a worker failed)", files[i].display()))) {
            Ok(Done::Reviewed(r, rendered)) => {
                match rendered {
                    Some(Ok(p)) => match &p.animation {
                        Some(g) => eprintln!("wrote {} and {} ({} frames)", p.picture.display(), g.display(), p.frames),
                        None => eprintln!("wrote {}", p.picture.display()),
                    },
                    Some(Err(e)) => {
                        eprintln!("error: not drawn: {e}");
                        unrendered += 1;
                    }
                    None => {}
                }
                reviews.push(*r)
            }
            Ok(Done::Filled { outcome, misses }) => filled.push((outcome, misses)),
            Err(e) => {
                eprintln!("error: {e}");
                unreadable = true;
            }
        }
    }
    if a.mode == Mode::Fill {
        return report_fill(&filled, a.json, out.unwrap_or(Path::new(".")), unreadable);
    }
    report_review(&reviews, a.json, unreadable)?;
    if unrendered > 0 {
        return Err(CliError { code: 1, error: anyhow::anyhow!("{unrendered} episodes could not be drawn (see above)") });
    }
    Ok(())
}

/// The review: the results table with today's outcomes, a line per episode, the reports.
fn report_review(reviews: &[Review], json: bool, unreadable: bool) -> CliResult {
    let outcomes: Vec<ReplayOutcome> = reviews.iter().map(|r| r.outcome.clone()).collect();
    let divergences: Vec<_> = outcomes.iter().filter_map(|o| o.divergence.clone()).collect();
    // Today's results: the reproduced ones, and the diverged episodes as continued.
    let mut today = outcomes.clone();
    for (o, r) in today.iter_mut().zip(reviews) {
        if o.result.is_none() {
            o.result = r.continued.clone();
        }
    }
    let left_out: Vec<&Review> = reviews.iter().filter(|r| r.outcome.result.is_none() && r.continued.is_none()).collect();
    let continued = reviews.iter().filter(|r| r.continued.is_some()).count();
    let results: Vec<_> = today.iter().filter_map(|o| o.result.clone()).collect();
    let items: Vec<_> = results.iter().map(|r| (r.target, metrics_of(r))).collect();
    let summary = summarize(&items);
    let lines: Vec<String> = reviews.iter().map(Review::line).collect();
    if json {
        let episodes: Vec<serde_json::Value> = reviews
            .iter()
            .map(|rv| {
                let o = &rv.outcome;
                let r = o.result.as_ref();
                serde_json::json!({
                    "id": o.id, "policy": o.policy, "path": o.path, "steps": o.steps, "final_hash": o.final_hash,
                    "recorded_hash": o.recorded_hash, "reproduced": o.reproduced,
                    "success": r.map(|r| r.success), "spl": r.map(|r| r.spl), "soft_spl": r.map(|r| r.soft_spl),
                    "distance_to_goal": r.map(|r| r.distance_to_goal), "path_length": r.map(|r| r.path_length),
                    "target": r.map(|r| r.target),
                    "diverged_at": o.divergence.as_ref().map(|d| d.step),
                    "divergence_kind": o.divergence.as_ref().map(|d| d.kind),
                    "recorded": rv.recorded.as_ref().map(|r| serde_json::json!({"success": r.success, "steps": r.steps, "spl": r.spl})),
                    "continued": rv.continued.as_ref().map(|r| serde_json::json!({"success": r.success, "steps": r.steps, "spl": r.spl})),
                    "not_continued": rv.not_continued,
                    "basis": rv.basis,
                })
            })
            .collect();
        let v = serde_json::json!({"episodes": episodes, "summary": summary, "divergences": divergences, "review": lines});
        println!("{}", serde_json::to_string_pretty(&v).map_err(CliError::failure)?);
    } else {
        // The same table as `run`, one block per policy, with today's outcomes.
        let runs = results_by_policy(&today);
        if !runs.is_empty() {
            print!("{}", results_table(&runs.iter().collect::<Vec<_>>()));
        }
        if continued > 0 {
            println!("({continued} diverged episodes are in the table with today's outcome, continued from their divergence)");
        }
        if !left_out.is_empty() {
            println!("({} diverged episodes are left out of the table: not continued)", left_out.len());
        }
        for o in &outcomes {
            if let Some(d) = &o.divergence {
                print!("\n[{} {}, {}] {d}", o.id, o.policy, o.path);
            }
        }
        let ok = outcomes.iter().filter(|o| o.reproduced).count();
        println!("\nreview: {} traces replayed, {ok} reproduced bit-exactly, {} diverged", outcomes.len(), divergences.len());
        let notes: Vec<String> = reviews.iter().filter_map(|r| r.basis.as_ref().map(|b| format!("{}: {b}", r.outcome.path))).collect();
        for l in lines.iter().filter(|l| reviews.len() <= 20 || !l.contains(": reproduced")) {
            println!("  {l}");
        }
        for n in notes.iter().filter(|n| !n.ends_with(": as recorded")) {
            println!("  note: {n}");
        }
    }
    if unreadable {
        return Err(CliError::usage(anyhow::anyhow!("some traces could not be replayed (see above)")));
    }
    if !divergences.is_empty() {
        return Err(CliError {
            code: 1,
            error: anyhow::anyhow!("{} of {} episodes diverged from their traces", divergences.len(), outcomes.len()),
        });
    }
    Ok(())
}

/// Fill mode's summary: the new traces, and how many requests the oracles answered.
fn report_fill(filled: &[(ReplayOutcome, histnav::run::replay::Misses)], json: bool, out: &Path, unreadable: bool) -> CliResult {
    let mut asked = histnav::run::replay::Misses::default();
    filled.iter().for_each(|(_, m)| asked.add(m));
    let untouched = filled.iter().filter(|(_, m)| m.total() == 0).count();
    if json {
        let v: Vec<_> = filled
            .iter()
            .map(|(o, m)| serde_json::json!({"id": o.id, "policy": o.policy, "path": o.path, "new_answers": m.total(), "new_answers_by_oracle": m.to_json(), "steps": o.steps, "final_hash": o.final_hash}))
            .collect();
        let all = serde_json::json!({"filled": v, "new_answers": asked.total(), "new_answers_by_oracle": asked.to_json()});
        println!("{}", serde_json::to_string_pretty(&all).map_err(CliError::failure)?);
    } else {
        println!(
            "filled {} traces into {}: {asked} requests answered by the oracles, the rest from the traces ({untouched} traces needed no new answer)",
            filled.len(),
            out.display()
        );
    }
    if unreadable {
        return Err(CliError::usage(anyhow::anyhow!("some traces could not be filled (see above)")));
    }
    Ok(())
}

fn fill(
    t: &Trace,
    basis: &Basis,
    vlm: Option<&VlmSpec>,
    prompts_dir: Option<String>,
    out: &Path,
    file: &Path,
) -> Result<(ReplayOutcome, histnav::run::replay::Misses), String> {
    if !t.header.config.is_builtin() {
        return Err(format!("{}: fill mode needs the live oracles this trace was recorded with ({})", t.path, t.header.config.sim));
    }
    let dest = out.join(file.file_name().unwrap_or_default());
    if dest.exists() && std::fs::canonicalize(&dest).ok() == std::fs::canonicalize(file).ok() {
        return Err(format!("{}: --out would overwrite the trace being filled; give another directory", t.path));
    }
    let (outcome, misses) = fill_trace(t, basis, vlm, prompts_dir, &dest).map_err(|e| e.to_string())?;
    eprintln!("{}: {misses} requests answered by the oracles, the rest from the trace → {}", t.path, dest.display());
    Ok((outcome, misses))
}
