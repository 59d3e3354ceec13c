//! Sharded evaluation: `--shard I/N` runs every N-th episode starting at I (for Slurm
//! array jobs or any batch scheduler). A shard is data the run's fingerprint covers; its
//! results file and their merge are [`crate::eval::shard_results`].

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

/// Text that is not a shard `I/N`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{0}` is not a shard I/N with 0 ≤ I < N (e.g. 0/4)")]
pub struct NotAShard(pub String);

impl std::str::FromStr for Shard {
    type Err = NotAShard;
    fn from_str(s: &str) -> Result<Self, NotAShard> {
        let bad = || NotAShard(s.into());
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
