//! `histnav replay`: re-runs the current code against recorded traces (or fills them),
//! prints the results table and any divergence report; exit 1 on a divergence, 2 on an
//! unreadable trace.

mod args;

use super::{CliError, CliResult};
pub use args::{Mode, ReplayArgs};
use histnav::eval::config::VlmSpec;
use histnav::eval::table::results_table;
use histnav::run::replay::{fill_into, results_by_policy, review_trace, ReplayOutcome, Replaying, Review, Reviewed};
use std::path::Path;
use std::sync::Arc;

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
                let (outcome, misses, dest) =
                    fill_into(&t, &how.basis(&t), vlm_override.as_ref(), prompts_dir.clone(), f, out, a.fill_partial)
                        .map_err(|e| e.to_string())?;
                eprintln!("{}: {misses} requests answered by the oracles, the rest from the trace → {}", t.path, dest.display());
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
    let r = Reviewed::of(reviews);
    if json {
        println!("{}", serde_json::to_string_pretty(&r.to_json()).map_err(CliError::failure)?);
    } else {
        // The same table as `run`, one block per policy, with today's outcomes.
        let runs = results_by_policy(&r.today);
        if !runs.is_empty() {
            print!("{}", results_table(&runs.iter().collect::<Vec<_>>()));
        }
        if r.continued > 0 {
            println!("({} diverged episodes are in the table with today's outcome, continued from their divergence)", r.continued);
        }
        if r.left_out > 0 {
            println!("({} diverged episodes are left out of the table: not continued)", r.left_out);
        }
        for o in reviews.iter().map(|r| &r.outcome) {
            if let Some(d) = &o.divergence {
                print!("\n[{} {}, {}] {d}", o.id, o.policy, o.path);
            }
        }
        let ok = reviews.iter().filter(|r| r.outcome.reproduced).count();
        println!("\nreview: {} traces replayed, {ok} reproduced bit-exactly, {} diverged", reviews.len(), r.divergences.len());
        let notes: Vec<String> = reviews.iter().filter_map(|r| r.basis.as_ref().map(|b| format!("{}: {b}", r.outcome.path))).collect();
        for l in r.lines.iter().filter(|l| reviews.len() <= 20 || !l.contains(": reproduced")) {
            println!("  {l}");
        }
        for n in notes.iter().filter(|n| !n.ends_with(": as recorded")) {
            println!("  note: {n}");
        }
    }
    if unreadable {
        return Err(CliError::usage(anyhow::anyhow!("some traces could not be replayed (see above)")));
    }
    if !r.divergences.is_empty() {
        return Err(CliError {
            code: 1,
            error: anyhow::anyhow!("{} of {} episodes diverged from their traces", r.divergences.len(), reviews.len()),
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
