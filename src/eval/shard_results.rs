//! A shard's results file, and `eval merge`: shard files put back together into exactly
//! what one unsharded run writes (same episodes in the same order, same summary, same
//! config — the same bytes), each checked to be a part of that run.

use crate::eval::fingerprint::{fingerprint, short, RunIdentity};
use crate::eval::metrics::summarize;
use crate::eval::results::{metrics_of, RunResults};
use crate::eval::shard::Shard;
use serde::{Deserialize, Serialize};

/// A shard's results file: the run's results for its episodes, where they belong, and
/// which run and shard they are of.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardResults {
    /// This shard's fingerprint ([`crate::eval::fingerprint`]; `results.fingerprint` is the
    /// whole run's).
    pub fingerprint: String,
    pub shard: Shard,
    /// Size of the whole episode set.
    pub total: usize,
    /// Position in the whole set of each of `results.episodes`.
    pub positions: Vec<usize>,
    /// The ids of the whole set, in order: which id belongs at which position.
    pub set_ids: Vec<String>,
    /// sha256 of the whole set's episode specs.
    pub episodes_sha256: String,
    pub results: RunResults,
}

impl ShardResults {
    /// A shard's results file for `results` of the part `identity` names.
    pub fn new(identity: &RunIdentity, mut results: RunResults) -> Option<ShardResults> {
        let shard = identity.shard?;
        results.fingerprint = Some(identity.run.clone());
        Some(ShardResults {
            fingerprint: identity.part.clone(),
            shard,
            total: identity.set_ids.len(),
            positions: identity.positions.clone(),
            set_ids: identity.set_ids.clone(),
            episodes_sha256: identity.episodes_sha256.clone(),
            results,
        })
    }
}

#[derive(Debug, thiserror::Error)]
pub enum MergeError {
    #[error("no shard files given")]
    Empty,
    #[error("{0}: not a shard results file (run with --shard I/N): {1}")]
    NotAShard(String, String),
    #[error("{file} is of another run than {first}: {what} differs ({a} vs {b}); merge the shards of one run")]
    OtherRun { file: String, first: String, what: String, a: String, b: String },
    #[error("shard {0}/{1} is missing")]
    Missing(usize, usize),
    #[error("shard {index}/{count} is given twice: {a} and {b}")]
    Duplicate { index: usize, count: usize, a: String, b: String },
    #[error("{0}: not what `run --shard` writes ({1}); was the file edited?")]
    Inconsistent(String, String),
    #[error("{file}: position {position} holds episode `{found}`, but the run's episode there is `{expected}` (a result was moved or copied from another file)")]
    WrongId { file: String, position: usize, found: String, expected: String },
}

/// Merges shards into the unsharded run's results. Everything the shards say of their run
/// is checked before a number is used: one run (the same fingerprint, recomputed from the
/// configuration and the set's ids), every shard once, each episode at its own position.
pub fn merge(shards: &[(String, ShardResults)]) -> Result<RunResults, MergeError> {
    let (first_name, first) = shards.first().ok_or(MergeError::Empty)?;
    let n = first.shard.count;
    let run_fp = fingerprint(&first.results.config, &first.results.episode_set, &first.set_ids, &first.episodes_sha256, None);
    let mut seen: Vec<Option<&str>> = vec![None; n];
    for (name, s) in shards {
        let other = |what: &str, a: String, b: String| MergeError::OtherRun {
            file: name.clone(),
            first: first_name.clone(),
            what: what.into(),
            a,
            b,
        };
        if s.shard.count != n {
            return Err(other("the shard count", n.to_string(), s.shard.count.to_string()));
        }
        if s.total != first.total {
            return Err(other("the episode set size", first.total.to_string(), s.total.to_string()));
        }
        if s.results.episode_set != first.results.episode_set {
            return Err(other("the episode set", first.results.episode_set.clone(), s.results.episode_set.clone()));
        }
        if s.results.config != first.results.config {
            return Err(other("the configuration", "…".into(), "…".into()));
        }
        if s.set_ids != first.set_ids || s.episodes_sha256 != first.episodes_sha256 {
            return Err(other("the episodes of the set", first.episodes_sha256.clone(), s.episodes_sha256.clone()));
        }
        // What a shard file says about itself must hold together, or it was edited.
        let bad = |what: String| MergeError::Inconsistent(name.clone(), what);
        if s.results.fingerprint.as_deref() != Some(run_fp.as_str()) {
            return Err(bad(format!(
                "its run fingerprint {} is not {} (what its configuration, episode set and code give)",
                s.results.fingerprint.as_deref().map_or("(none)", short),
                short(&run_fp)
            )));
        }
        let part = fingerprint(&s.results.config, &s.results.episode_set, &s.set_ids, &s.episodes_sha256, Some(s.shard));
        if s.fingerprint != part {
            return Err(bad(format!(
                "its shard fingerprint {} is not shard {}/{n}'s {}",
                short(&s.fingerprint),
                s.shard.index,
                short(&part)
            )));
        }
        if s.set_ids.len() != s.total {
            return Err(bad(format!("{} ids for a set of {}", s.set_ids.len(), s.total)));
        }
        if s.shard.index >= n {
            return Err(bad(format!("shard {} of {n}", s.shard.index)));
        }
        if s.positions != s.shard.positions(s.total) {
            return Err(bad(format!("its positions are not those of shard {}/{n} of {} episodes", s.shard.index, s.total)));
        }
        if s.positions.len() != s.results.episodes.len() {
            return Err(bad(format!("{} positions for {} episodes", s.positions.len(), s.results.episodes.len())));
        }
        for (&position, e) in s.positions.iter().zip(&s.results.episodes) {
            let expected = &s.set_ids[position];
            if &e.id != expected {
                return Err(MergeError::WrongId { file: name.clone(), position, found: e.id.clone(), expected: expected.clone() });
            }
            if e.policy != s.results.config.agent.policy {
                return Err(bad(format!("episode `{}` is a {} result in a {} run", e.id, e.policy, s.results.config.agent.policy)));
            }
        }
        let items: Vec<_> = s.results.episodes.iter().map(|e| (e.target, metrics_of(e))).collect();
        // Compared as written (a NaN mean of no episodes is `null` on both sides).
        if serde_json::to_value(summarize(&items)).ok() != serde_json::to_value(&s.results.summary).ok() {
            return Err(bad("its summary is not that of its episodes".into()));
        }
        if let Some(a) = seen[s.shard.index].replace(name) {
            return Err(MergeError::Duplicate { index: s.shard.index, count: n, a: a.into(), b: name.clone() });
        }
    }
    if let Some(i) = seen.iter().position(|x| x.is_none()) {
        return Err(MergeError::Missing(i, n));
    }
    let mut distinct = std::collections::BTreeSet::new();
    if let Some(dup) = first.set_ids.iter().find(|id| !distinct.insert(id.as_str())) {
        return Err(MergeError::Inconsistent(first_name.clone(), format!("the set names episode `{dup}` twice")));
    }
    let mut slots = vec![None; first.total];
    for (_, s) in shards {
        for (pos, e) in s.positions.iter().zip(&s.results.episodes) {
            slots[*pos] = Some(e.clone());
        }
    }
    let episodes: Vec<_> = slots.into_iter().flatten().collect();
    let items: Vec<_> = episodes.iter().map(|e| (e.target, metrics_of(e))).collect();
    Ok(RunResults {
        fingerprint: Some(run_fp),
        summary: summarize(&items),
        episodes,
        config: first.results.config.clone(),
        episode_set: first.results.episode_set.clone(),
    })
}
