use super::{CliError, CliResult};
use clap::{Args, ValueEnum};
use histnav::eval::metrics::summarize;
use histnav::eval::runner::{metrics_of, RunResults};
use histnav::eval::table::results_table;
use histnav::oracle::vlm::prompt::Prompts;
use histnav::trace::reader::read_trace;
use histnav::trace::replay::{record_builtin, replay_trace, ReplayOutcome};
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

/// Every *.mcap under the given paths, sorted within each directory.
pub fn collect(paths: &[PathBuf]) -> Result<Vec<PathBuf>, CliError> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            let mut v: Vec<PathBuf> = std::fs::read_dir(p)
                .map_err(|e| CliError::usage(anyhow::anyhow!("cannot read {}: {e}", p.display())))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|x| x == "mcap"))
                .collect();
            v.sort();
            out.extend(v);
        } else if p.exists() {
            out.push(p.clone());
        } else {
            return Err(CliError::usage(anyhow::anyhow!("{}: no such file or directory", p.display())));
        }
    }
    if out.is_empty() {
        return Err(CliError::usage(anyhow::anyhow!("no .mcap traces found in {:?}", paths)));
    }
    Ok(out)
}

pub fn run(a: ReplayArgs) -> CliResult {
    let files = collect(&a.paths)?;
    let prompts = match &a.prompts {
        Some(dir) => Some(Arc::new(Prompts::load(dir).map_err(CliError::usage)?)),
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
            Some(h) => histnav::eval::runner::VlmSpec::Http(h),
            None => histnav::eval::runner::VlmSpec::Simulated(Default::default()),
        }),
    };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(a.threads.max(1)).build().map_err(CliError::failure)?;
    // Largest files first, taken one at a time from a shared queue by every worker
    // (greedy longest-first), so the longest episodes do not start last and leave a core
    // idle at the end; the outcomes are put back in file order.
    let mut order: Vec<usize> = (0..files.len()).collect();
    order.sort_by_key(|&i| std::cmp::Reverse(std::fs::metadata(&files[i]).map(|m| m.len()).unwrap_or(0)));
    let next = std::sync::atomic::AtomicUsize::new(0);
    let slots: Vec<std::sync::Mutex<Option<Result<ReplayOutcome, String>>>> = files.iter().map(|_| std::sync::Mutex::new(None)).collect();
    let work = || {
        while let Some(&i) = order.get(next.fetch_add(1, std::sync::atomic::Ordering::Relaxed)) {
            let f = &files[i];
            let outcome = read_trace(f).map_err(|e| e.to_string()).and_then(|t| match a.mode {
                Mode::Replay => replay_trace(&t, prompts.clone()).map_err(|e| e.to_string()),
                Mode::Fill => fill(&t, prompts.clone(), vlm_override.as_ref(), a.out.as_deref().expect("checked"), f),
            });
            if let Ok(mut slot) = slots[i].lock() {
                *slot = Some(outcome);
            }
        }
    };
    pool.install(|| rayon::scope(|s| (0..a.threads.max(1)).for_each(|_| s.spawn(|_| work()))));
    let outcomes = slots.into_iter().enumerate().map(|(i, s)| {
        s.into_inner().ok().flatten().unwrap_or_else(|| Err(format!("{}: not replayed (a worker failed)", files[i].display())))
    });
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
        let mut policies: Vec<_> = results.iter().map(|r| r.policy).collect();
        policies.sort();
        policies.dedup();
        let runs: Vec<RunResults> = policies
            .iter()
            .map(|&p| {
                let eps: Vec<_> = results.iter().filter(|r| r.policy == p).cloned().collect();
                let items: Vec<_> = eps.iter().map(|r| (r.target, metrics_of(r))).collect();
                let cfg = good.iter().find(|o| o.policy == p).map(|o| o.config.clone()).expect("a replayed trace of this policy");
                RunResults { summary: summarize(&items), episodes: eps, config: cfg, episode_set: "replay".into() }
            })
            .collect();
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

fn fill(
    t: &histnav::trace::reader::Trace,
    prompts: Option<Arc<Prompts>>,
    vlm: Option<&histnav::eval::runner::VlmSpec>,
    out: &Path,
    file: &Path,
) -> Result<ReplayOutcome, String> {
    if t.header.config.sim != "builtin (simulated)" {
        return Err(format!("{}: fill mode needs the live oracles this trace was recorded with ({})", t.path, t.header.config.sim));
    }
    let prompts = prompts.unwrap_or_else(|| Arc::new(t.header.prompts.clone()));
    let dest = out.join(file.file_name().unwrap_or_default());
    if dest.exists() && std::fs::canonicalize(&dest).ok() == std::fs::canonicalize(file).ok() {
        return Err(format!("{}: --out would overwrite the trace being filled; give another directory", t.path));
    }
    let mut cfg = t.header.config.clone();
    if let Some(v) = vlm {
        cfg.vlm = v.clone();
    }
    let (result, _, misses) = record_builtin(&cfg, &prompts, &t.header.episode, &dest, Some(t)).map_err(|e| e.to_string())?;
    eprintln!("{}: {misses} requests answered live, the rest from the trace → {}", t.path, dest.display());
    Ok(ReplayOutcome {
        path: dest.display().to_string(),
        id: t.header.episode.id.clone(),
        policy: t.header.config.agent.policy,
        steps: result.steps,
        final_hash: result.final_hash.clone(),
        recorded_hash: t.footer.as_ref().map(|f| f.final_hash.clone()).unwrap_or_default(),
        reproduced: true,
        result: Some(result),
        divergence: None,
        config: cfg,
    })
}
