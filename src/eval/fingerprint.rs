//! Run fingerprints: the promise that a number histnav writes says which run made it.
//!
//! A run's fingerprint is the sha256 of everything that decides its numbers — the
//! resolved [`RunConfig`], the episode set's source and its ids in order, a hash of the
//! episode specs themselves, the shard (for a shard's own fingerprint), and the code's
//! result-affecting versions ([`RESULTS_VERSION`] and the oracles' versions). Every results file, shard file and journal line carries one; every verb that
//! combines or resumes recomputes it from what it is given and refuses data whose
//! fingerprint is another's. Two tables that show the same short fingerprint
//! ([`short`]) come from the same run.
//!
//! The fingerprint names a run; it does not seal a file against edits — that is
//! [`crate::eval::sealed`]'s checksum.

use crate::eval::config::RunConfig;
use crate::eval::episodes::EpisodeSet;
use crate::eval::shard::Shard;
use serde::Serialize;

/// The version of what a run computes from its configuration and episodes. Bump it (and
/// say why in CHANGELOG) with any change of code that can change a number in a results
/// file for the same configuration: a journal or shard written before then is then
/// another run's, refused by name, never merged with today's. 2: the failure cause
/// `approach_stopped_short` (some `false_positive_stop`s are now it).
pub const RESULTS_VERSION: u32 = 2;

/// How many hex digits of a fingerprint a table shows.
pub const SHORT_LEN: usize = 12;

/// The fingerprint as tables show it.
pub fn short(fingerprint: &str) -> &str {
    fingerprint.get(..SHORT_LEN).unwrap_or(fingerprint)
}

/// Everything that decides a run's numbers, in the form that is hashed.
#[derive(Serialize)]
struct Identity<'a> {
    results_version: u32,
    oracle_versions: [u32; 4],
    config: &'a RunConfig,
    episode_set: &'a str,
    ids: &'a [String],
    episodes_sha256: &'a str,
    #[serde(skip_serializing_if = "Option::is_none")]
    shard: Option<Shard>,
}

/// sha256 of the episode specs (their JSON, in order): ids alone do not say where an
/// episode starts or what it looks for.
pub fn episodes_sha256(set: &EpisodeSet) -> String {
    crate::math::sha256_hex(serde_json::to_string(&set.episodes).unwrap_or_default().as_bytes())
}

/// The fingerprint of a run of `config` over the set `episode_set` (its source) whose ids
/// are `ids` in order and whose specs hash to `episodes_sha256`; of one shard of it when
/// `shard` is given.
pub fn fingerprint(config: &RunConfig, episode_set: &str, ids: &[String], episodes_sha256: &str, shard: Option<Shard>) -> String {
    use crate::oracle::key::*;
    let identity = Identity {
        results_version: RESULTS_VERSION,
        oracle_versions: [VLM_ORACLE_VERSION, DETECTOR_ORACLE_VERSION, SEGMENTER_ORACLE_VERSION, POINTNAV_ORACLE_VERSION],
        config,
        episode_set,
        ids,
        episodes_sha256,
        shard,
    };
    // A RunConfig and strings always serialize; an empty string would only make every
    // fingerprint the same one, which the comparisons would then catch as equal runs.
    crate::math::sha256_hex(&rmp_serde::to_vec_named(&identity).unwrap_or_default())
}

/// Who a run is: its fingerprint and the episode set it is bound to, as journals and shard
/// files carry it.
#[derive(Debug, Clone, PartialEq)]
pub struct RunIdentity {
    /// The whole run's fingerprint (no shard): what its results file carries.
    pub run: String,
    /// This part's fingerprint: the shard's when sharded, else the run's.
    pub part: String,
    pub shard: Option<Shard>,
    /// The ids of the whole set, in order.
    pub set_ids: Vec<String>,
    pub episodes_sha256: String,
    /// The positions (in the whole set) this part runs, in order.
    pub positions: Vec<usize>,
}

impl RunIdentity {
    /// The identity of a run of `config` over `set`, or of its shard.
    pub fn new(config: &RunConfig, set: &EpisodeSet, shard: Option<Shard>) -> RunIdentity {
        let set_ids: Vec<String> = set.episodes.iter().map(|e| e.id.clone()).collect();
        let episodes_sha256 = episodes_sha256(set);
        let run = fingerprint(config, &set.source, &set_ids, &episodes_sha256, None);
        let part = match shard {
            Some(_) => fingerprint(config, &set.source, &set_ids, &episodes_sha256, shard),
            None => run.clone(),
        };
        let positions = match shard {
            Some(s) => s.positions(set_ids.len()),
            None => (0..set_ids.len()).collect(),
        };
        RunIdentity { run, part, shard, set_ids, episodes_sha256, positions }
    }

    /// The id of the episode at `position` of the whole set.
    pub fn id_at(&self, position: usize) -> Option<&str> {
        self.set_ids.get(position).map(String::as_str)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::agent::Policy;

    fn cfg(seed: u64) -> RunConfig {
        RunConfig::new(Policy::Fbe, Default::default(), &Default::default(), seed)
    }

    #[test]
    fn every_input_that_decides_the_numbers_changes_the_fingerprint() {
        let set = crate::eval::episodes::generate(4, 7);
        let base = RunIdentity::new(&cfg(0), &set, None);
        assert_eq!(base, RunIdentity::new(&cfg(0), &set, None), "a pure function of its inputs");
        assert_ne!(base.run, RunIdentity::new(&cfg(5), &set, None).run, "the seed");
        let mut other = set.clone();
        other.source = "builtin:4@8".into();
        assert_ne!(base.run, RunIdentity::new(&cfg(0), &other, None).run, "the source");
        let mut swapped = set.clone();
        swapped.episodes.swap(0, 1);
        assert_ne!(base.run, RunIdentity::new(&cfg(0), &swapped, None).run, "the order");
        let mut moved = set.clone();
        moved.episodes[2].start.x += 0.05;
        assert_ne!(base.run, RunIdentity::new(&cfg(0), &moved, None).run, "a spec");
        let s0 = RunIdentity::new(&cfg(0), &set, Some(Shard { index: 0, count: 2 }));
        let s1 = RunIdentity::new(&cfg(0), &set, Some(Shard { index: 1, count: 2 }));
        assert_eq!((s0.run == base.run, s1.run == base.run), (true, true), "a shard belongs to its run");
        assert!(s0.part != s1.part && s0.part != base.run, "each shard has its own");
        assert_eq!(s1.positions, vec![1, 3]);
    }
}
