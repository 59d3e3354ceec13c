//! Fill mode: a new trace recorded from an old one — what the old trace holds is served
//! from it, only the rest is asked of the oracles (the answer layer in fill mode, inside
//! the recorder).

use super::today::Basis;
use super::verify::ReplayOutcome;
use crate::eval::config::VlmSpec;
use crate::run::answers::Misses;
use crate::run::builtin_world::builtin_env;
use crate::run::oracle_set::OracleSet;
use crate::run::record::record_episode;
use crate::run::RunContext;
use crate::run::{RunError, Trace};
use std::path::Path;

/// Fill mode for one builtin trace: serves what `t` holds, asks the configured oracles
/// (simulated, or `vlm` instead of the recorded VLM) only for the rest, and writes the new
/// trace to `dest` with `basis`'s configuration and prompts. Its header keeps the recorded
/// options (with `vlm` and `prompts_dir` as given now). Returns the outcome and how many
/// requests were answered by the oracles rather than the trace.
pub fn fill_trace(
    t: &Trace,
    basis: &Basis,
    vlm: Option<&VlmSpec>,
    prompts_dir: Option<String>,
    dest: &Path,
) -> Result<(ReplayOutcome, Misses), RunError> {
    let prompts = basis.prompts.clone();
    let mut cfg = basis.cfg.clone();
    let mut options = t.header.options.clone();
    if let Some(v) = vlm {
        cfg.vlm = v.clone();
        if let Some(o) = options.as_mut() {
            o.vlm = match v {
                VlmSpec::Http(h) => Some(h.clone()),
                VlmSpec::Simulated(_) => None,
            };
        }
    }
    if let (Some(o), Some(dir)) = (options.as_mut(), prompts_dir) {
        o.prompts_dir = Some(dir);
    }
    let spec = &t.header.episode;
    let mut o = OracleSet::new(&cfg, &spec.id)?;
    let (env, _) = builtin_env(&cfg, spec);
    let ctx = RunContext { cfg: &cfg, options: options.as_ref(), prompts: &prompts };
    let rec = record_episode(ctx, spec, env, o.borrow(&cfg), dest, Some(t))?;
    let outcome = ReplayOutcome {
        path: dest.display().to_string(),
        id: spec.id.clone(),
        policy: cfg.agent.policy,
        steps: rec.result.steps,
        final_hash: rec.result.final_hash.clone(),
        recorded_hash: t.footer.as_ref().map(|f| f.final_hash.clone()).unwrap_or_default(),
        reproduced: rec.misses.total() == 0 && t.footer.as_ref().is_some_and(|f| f.final_hash == rec.result.final_hash),
        result: Some(rec.result),
        divergence: None,
        config: cfg,
    };
    Ok((outcome, rec.misses))
}

/// Why a trace was not filled.
#[derive(Debug, thiserror::Error)]
pub enum FillError {
    #[error("{path}: not filled, the trace is partial ({why}); pass --fill-partial to fill it anyway")]
    Partial { path: String, why: String },
    #[error("{path}: fill mode needs the live oracles this trace was recorded with ({sim})")]
    NotBuiltin { path: String, sim: String },
    #[error("{path}: --out would overwrite the trace being filled; give another directory")]
    WouldOverwrite { path: String },
    #[error(transparent)]
    Run(#[from] RunError),
}

/// [`fill_trace`] of the trace read from `file` into the directory `out` (same file name),
/// refused for a partial trace (unless `partial`), for one recorded outside the builtin
/// world, and where the new trace would replace the old one.
pub fn fill_into(
    t: &Trace,
    basis: &Basis,
    vlm: Option<&VlmSpec>,
    prompts_dir: Option<String>,
    file: &Path,
    out: &Path,
    partial: bool,
) -> Result<(ReplayOutcome, Misses, std::path::PathBuf), FillError> {
    if let (Some(why), false) = (t.incompleteness(), partial) {
        return Err(FillError::Partial { path: t.path.clone(), why });
    }
    if !t.header.config.is_builtin() {
        return Err(FillError::NotBuiltin { path: t.path.clone(), sim: t.header.config.sim.clone() });
    }
    let dest = out.join(file.file_name().unwrap_or_default());
    if dest.exists() && std::fs::canonicalize(&dest).ok() == std::fs::canonicalize(file).ok() {
        return Err(FillError::WouldOverwrite { path: t.path.clone() });
    }
    let (outcome, misses) = fill_trace(t, basis, vlm, prompts_dir, &dest)?;
    Ok((outcome, misses, dest))
}
