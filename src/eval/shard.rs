//! Sharded evaluation: `--shard I/N` runs every N-th episode starting at I (for Slurm
//! array jobs or any batch scheduler); `eval merge` puts shard files back together into
//! exactly what one unsharded run writes (same episodes in the same order, same summary,
//! same config — the same bytes).

use crate::eval::metrics::summarize;
use crate::eval::results::{metrics_of, RunResults};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("`{s}` is not a shard I/N with 0 ≤ I < N (e.g. 0/4)");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count): (usize, usize) = (i.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

impl Shard {
    /// The positions of a set of `n` episodes this shard runs.
    pub fn positions(&self, n: usize) -> Vec<usize> {
        (self.index..n).step_by(self.count).collect()
    }
}

/// A shard's results file: the run's results for its episodes, plus where they belong.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardResults {
    pub shard: Shard,
    /// Size of the whole episode set.
    pub total: usize,
    /// Position in the whole set of each of `results.episodes`.
    pub positions: Vec<usize>,
    pub results: RunResults,
}

#[derive(Debug, thiserror::Error)]
pub enum MergeError {
    #[error("no shard files given")]
    Empty,
    #[error("{0}: not a shard results file (run with --shard I/N): {1}")]
    NotAShard(String, String),
    #[error("shards disagree on {what}: {a} vs {b}")]
    Mismatch { what: String, a: String, b: String },
    #[error("shard {0}/{1} is missing")]
    Missing(usize, usize),
    #[error("shard {0}/{1} is given twice")]
    Duplicate(usize, usize),
    #[error("{0}: not what `run --shard` writes ({1}); was the file edited?")]
    Inconsistent(String, String),
}

/// Merges shards into the unsharded run's results.
pub fn merge(shards: &[(String, ShardResults)]) -> Result<RunResults, MergeError> {
    let (_, first) = shards.first().ok_or(MergeError::Empty)?;
    let n = first.shard.count;
    let mut seen = vec![false; n];
    for (name, s) in shards {
        let mism = |what: &str, a: String, b: String| MergeError::Mismatch { what: format!("{what} ({name})"), a, b };
        if s.shard.count != n {
            return Err(mism("the shard count", n.to_string(), s.shard.count.to_string()));
        }
        if s.total != first.total {
            return Err(mism("the episode set size", first.total.to_string(), s.total.to_string()));
        }
        if s.results.config != first.results.config {
            return Err(mism("the configuration", "…".into(), "…".into()));
        }
        if s.results.episode_set != first.results.episode_set {
            return Err(mism("the episode set", first.results.episode_set.clone(), s.results.episode_set.clone()));
        }
        // What a shard file says about itself must hold together, or it was edited.
        let bad = |what: String| MergeError::Inconsistent(name.clone(), what);
        if s.shard.index >= n {
            return Err(bad(format!("shard {} of {n}", s.shard.index)));
        }
        if s.positions != s.shard.positions(s.total) {
            return Err(bad(format!("its positions are not those of shard {}/{n} of {} episodes", s.shard.index, s.total)));
        }
        if s.positions.len() != s.results.episodes.len() {
            return Err(bad(format!("{} positions for {} episodes", s.positions.len(), s.results.episodes.len())));
        }
        if std::mem::replace(&mut seen[s.shard.index], true) {
            return Err(MergeError::Duplicate(s.shard.index, n));
        }
    }
    if let Some(i) = seen.iter().position(|&x| !x) {
        return Err(MergeError::Missing(i, n));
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
        summary: summarize(&items),
        episodes,
        config: first.results.config.clone(),
        episode_set: first.results.episode_set.clone(),
    })
}
