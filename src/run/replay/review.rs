//! The review of a trace: replayed against today's configuration and prompts (or the
//! recorded ones, [`super::today`]); a diverged episode is continued with today's code in
//! the builtin world, answered from the trace where it can be and by the oracles otherwise.

use super::today::{self, Basis, Replaying};
use super::verify::{replay_trace, ReplayOutcome};
use crate::eval::config::{RunConfig, VlmSpec};
use crate::eval::results::EpisodeResult;
use crate::oracle::layer::LayeredOracles;
use crate::run::answers::{Answers, ReplayLayer};
use crate::run::builtin_world::builtin_env;
use crate::run::drive::drive;
use crate::run::oracle_set::OracleSet;
use crate::run::{RunError, Trace};
use crate::trace::TraceError;
use serde::{Deserialize, Serialize};
use std::sync::atomic::AtomicU32;

/// What a review of one trace found: the replay's outcome against today's configuration
/// (or the recorded one), and for a diverged episode today's outcome, continued from the
/// divergence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Review {
    pub outcome: ReplayOutcome,
    /// What the replay was checked against when it was not today's rebuild, in words.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub basis: Option<String>,
    /// The recorded result (the trace's footer).
    pub recorded: Option<EpisodeResult>,
    /// A diverged episode run on with today's code in the builtin world: answers the trace
    /// holds are served from it, the rest asked of the simulated oracles (or the live
    /// ones, when asked for).
    pub continued: Option<EpisodeResult>,
    /// Why a diverged episode was not continued.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub not_continued: Option<String>,
}

/// Whether every oracle of `cfg` is simulated.
fn simulated_oracles(cfg: &RunConfig) -> bool {
    matches!(cfg.vlm, VlmSpec::Simulated(_))
        && cfg.detector_model.is_none()
        && cfg.segmenter_model.is_none()
        && cfg.pointnav_model.is_none()
}

/// Replays `t` against `how`'s configuration and prompts and, when it diverges, runs the
/// episode on with today's code ([`Review::continued`]). `live` lets a trace recorded with
/// live oracles be continued against them (they must be reachable).
pub fn review_trace(t: &Trace, how: &Replaying, live: bool) -> Result<Review, TraceError> {
    let basis = how.basis(t);
    let recorded = t.footer.as_ref().and_then(|f| f.result.clone());
    let outcome = match today::changes(t, &basis) {
        Some(d) => {
            if let Some(why) = t.incompleteness() {
                return Err(TraceError::Invalid {
                    path: t.path.clone(),
                    message: format!("partial trace, not replayable as a whole: {why}"),
                });
            }
            ReplayOutcome {
                path: t.path.clone(),
                id: t.header.episode.id.clone(),
                policy: t.header.config.agent.policy,
                steps: 0,
                final_hash: String::new(),
                recorded_hash: t.footer.as_ref().map(|f| f.final_hash.clone()).unwrap_or_default(),
                reproduced: false,
                result: None,
                divergence: Some(*d),
                config: t.header.config.clone(),
            }
        }
        None => replay_trace(t, Some(basis.prompts.clone()))?,
    };
    let (mut continued, mut not_continued) = (None, None);
    if outcome.divergence.is_some() {
        if !basis.cfg.is_builtin() {
            not_continued = Some(format!("recorded in {}, which only that simulator can continue", basis.cfg.sim));
        } else if !simulated_oracles(&basis.cfg) && !live {
            not_continued = Some("recorded with live oracles: pass --continue-live to ask them".into());
        } else {
            match continue_episode(t, &basis) {
                Ok(r) => continued = Some(r),
                Err(e) => not_continued = Some(format!("could not be continued: {e}")),
            }
        }
    }
    Ok(Review { outcome, basis: basis.note, recorded, continued, not_continued })
}

/// Runs the episode of `t` with today's code and `basis`, in the builtin world, answering
/// from the trace where it can and from the configured oracles otherwise. Writes nothing.
pub fn continue_episode(t: &Trace, basis: &Basis) -> Result<EpisodeResult, RunError> {
    let (cfg, spec) = (&basis.cfg, &t.header.episode);
    let mut o = OracleSet::new(cfg, &spec.id)?;
    let (mut env, _) = builtin_env(cfg, spec);
    let step = AtomicU32::new(0);
    let layer = ReplayLayer::fill(Answers::new(t, &step));
    let mut filled = LayeredOracles::new(&layer, o.borrow(cfg));
    let (result, _) = drive(cfg, &basis.prompts, spec, &mut env, filled.oracles(), |_, _| Ok(()))?;
    Ok(result)
}

/// An episode's outcome in a few words: "success in 69 steps", "failure at 500 steps".
pub fn in_words(r: &EpisodeResult) -> String {
    if r.success {
        format!("success in {} steps", r.steps)
    } else {
        format!("failure at {} steps", r.steps)
    }
}

impl Review {
    /// One line for the review summary: the episode, policy and file, and what became of it.
    pub fn line(&self) -> String {
        let o = &self.outcome;
        let who = format!("{} {} ({})", o.id, o.policy, o.path);
        let Some(d) = &o.divergence else {
            return format!("{who}: reproduced{}", self.recorded.as_ref().map(|r| format!(", {}", in_words(r))).unwrap_or_default());
        };
        let fields: Vec<&str> = d.differing_fields.iter().map(|f| f.field.as_str()).collect();
        let what = if fields.is_empty() { d.kind.to_string() } else { format!("{}: {}", d.kind, fields.join(", ")) };
        let was = self.recorded.as_ref().map(in_words).unwrap_or_else(|| "no recorded result".into());
        let now = match (&self.continued, &self.not_continued) {
            (Some(r), _) => in_words(r),
            (None, Some(why)) => format!("not continued ({why})"),
            (None, None) => "not continued".into(),
        };
        format!("{who}: diverged at step {} ({what}); {was} → {now}", d.step)
    }
}

/// What the reviews of a folder of traces add up to: today's outcomes (the reproduced
/// ones, and the diverged episodes as continued), the divergences, and one line each.
pub struct Reviewed<'r> {
    pub reviews: &'r [Review],
    /// Each trace's outcome, the result of a diverged one replaced by its continuation.
    pub today: Vec<ReplayOutcome>,
    pub divergences: Vec<crate::oracle::Divergence>,
    /// Diverged episodes continued with today's code.
    pub continued: usize,
    /// Diverged episodes not continued: no result today.
    pub left_out: usize,
    /// The ObjectNav summary of today's results.
    pub summary: crate::eval::metrics::Summary,
    pub lines: Vec<String>,
}

impl<'r> Reviewed<'r> {
    pub fn of(reviews: &'r [Review]) -> Self {
        use crate::eval::results::metrics_of;
        let mut today: Vec<ReplayOutcome> = reviews.iter().map(|r| r.outcome.clone()).collect();
        let divergences = today.iter().filter_map(|o| o.divergence.clone()).collect();
        for (o, r) in today.iter_mut().zip(reviews) {
            if o.result.is_none() {
                o.result = r.continued.clone();
            }
        }
        let items: Vec<_> = today.iter().filter_map(|o| o.result.as_ref()).map(|r| (r.target, metrics_of(r))).collect();
        Reviewed {
            reviews,
            divergences,
            continued: reviews.iter().filter(|r| r.continued.is_some()).count(),
            left_out: reviews.iter().filter(|r| r.outcome.result.is_none() && r.continued.is_none()).count(),
            summary: crate::eval::metrics::summarize(&items),
            lines: reviews.iter().map(Review::line).collect(),
            today,
        }
    }

    /// `replay --json`: every episode's outcome, the summary, the divergences, the lines.
    pub fn to_json(&self) -> serde_json::Value {
        let brief = |r: &EpisodeResult| serde_json::json!({"success": r.success, "steps": r.steps, "spl": r.spl});
        let episodes: Vec<serde_json::Value> = self
            .reviews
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
                    "recorded": rv.recorded.as_ref().map(brief),
                    "continued": rv.continued.as_ref().map(brief),
                    "not_continued": rv.not_continued,
                    "basis": rv.basis,
                })
            })
            .collect();
        serde_json::json!({"episodes": episodes, "summary": self.summary, "divergences": self.divergences, "review": self.lines})
    }
}
