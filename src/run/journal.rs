//! The run journal: each finished episode's result appended durably (written, flushed
//! and synced to disk) as it finishes, so a run that is killed, preempted or stopped
//! keeps every episode it finished, and `--resume` goes on from there.
//!
//! Format: JSON lines, each sealed with its own checksum ([`crate::eval::sealed`]). The
//! first line says what run the journal belongs to (its fingerprint, shard, configuration
//! and episode set); each further line is one finished episode: the run's fingerprint, its
//! position in the whole set, its id and its result. `--resume` checks every line against
//! the run it resumes and refuses, by line and field, anything that is not that run's; a
//! torn last line (the process died while writing it) is dropped. Floats round-trip exactly (serde_json's `float_roundtrip`), so results
//! rebuilt from a journal are the bytes an uninterrupted run writes.

use crate::eval::config::RunConfig;
use crate::eval::fingerprint::{short, RunIdentity};
use crate::eval::results::EpisodeResult;
use crate::eval::sealed;
use crate::eval::shard::Shard;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The journal format: 2 seals every line and binds it to its run's fingerprint.
const JOURNAL_FORMAT: u32 = 2;

/// Journals larger than this are refused by default (`--max-journal-bytes` raises it):
/// an entry is about 1.5 KB.
pub const MAX_JOURNAL_BYTES: u64 = 256 << 20;

#[derive(Debug, Serialize, Deserialize)]
struct Opening {
    journal: u32,
    /// The fingerprint of the run (or shard) the journal is of.
    fingerprint: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    shard: Option<Shard>,
    episode_set: String,
    config: RunConfig,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Entry {
    fingerprint: String,
    /// The episode's position in the whole set (not in the shard).
    position: usize,
    id: String,
    result: EpisodeResult,
}

#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    #[error("journal {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("journal {path} belongs to another run ({what}): resume with the same command, or start afresh without --resume")]
    OtherRun { path: String, what: String },
    #[error("journal {path} is not a histnav run journal: {message}")]
    NotAJournal { path: String, message: String },
    #[error("journal {path}, line {line}: {what}; the journal was edited, damaged or mixed with another run's, so it is not resumed (start afresh without --resume)")]
    BadLine { path: String, line: usize, what: String },
}

/// An open journal: the results it holds, and the file new ones are appended to.
pub struct Journal {
    path: PathBuf,
    /// The run's identity: entries are bound to its fingerprint and positions.
    identity: RunIdentity,
    /// Finished episodes by their position in the whole set.
    done: BTreeMap<usize, EpisodeResult>,
    file: Mutex<std::fs::File>,
}

impl Journal {
    /// The journal beside a results file: `<out>.journal`.
    pub fn path_for(out: &Path) -> PathBuf {
        let mut p = out.as_os_str().to_owned();
        p.push(".journal");
        PathBuf::from(p)
    }

    /// Starts a new journal at `path` (replacing one there) for the run `identity` names.
    pub fn create(path: &Path, cfg: &RunConfig, episode_set: &str, identity: &RunIdentity) -> Result<Journal, JournalError> {
        let io = |source| JournalError::Io { path: path.display().to_string(), source };
        let mut file = std::fs::File::create(path).map_err(io)?;
        let opening = Opening {
            journal: JOURNAL_FORMAT,
            fingerprint: identity.part.clone(),
            shard: identity.shard,
            episode_set: episode_set.to_string(),
            config: cfg.clone(),
        };
        let line = sealed::seal_line(&opening).map_err(|e| io(std::io::Error::other(e)))?;
        writeln!(file, "{line}").and_then(|_| file.sync_data()).map_err(io)?;
        Ok(Journal { path: path.to_path_buf(), identity: identity.clone(), done: BTreeMap::new(), file: Mutex::new(file) })
    }

    /// Opens the journal at `path` to resume the run `identity` names: it must be that
    /// run's, and every line must check — its seal, its fingerprint, its position (one of
    /// the run's, once) and the id at that position. A torn last line (no newline: the
    /// process died while writing it) is dropped, and that episode runs again; anything
    /// else is refused, naming the line and what is wrong with it.
    pub fn resume(path: &Path, cfg: &RunConfig, episode_set: &str, identity: &RunIdentity, cap: u64) -> Result<Journal, JournalError> {
        let shown = path.display().to_string();
        let io = |source| JournalError::Io { path: shown.clone(), source };
        let text = crate::eval::episodes::read_capped(path, cap, "--max-journal-bytes").map_err(io)?;
        let mut lines = text.split_inclusive('\n');
        let first = lines.next().unwrap_or("");
        let not_journal = |message: String| JournalError::NotAJournal { path: shown.clone(), message };
        let opening = sealed::open(first.trim_end()).map_err(|e| not_journal(format!("line 1: {e}")))?;
        match opening.get("journal").and_then(|v| v.as_u64()) {
            Some(v) if v == JOURNAL_FORMAT as u64 => {}
            Some(v) => return Err(JournalError::OtherRun { path: shown, what: format!("it is a format-{v} journal of an older histnav") }),
            None => return Err(not_journal("line 1 names no journal format".into())),
        }
        let opening: Opening = serde_json::from_value(opening).map_err(|e| not_journal(format!("line 1: {e}")))?;
        if opening.fingerprint != identity.part {
            return Err(JournalError::OtherRun { path: shown, what: what_differs(&opening, cfg, episode_set, identity) });
        }
        let positions: std::collections::BTreeSet<usize> = identity.positions.iter().copied().collect();
        let mut done = BTreeMap::new();
        let mut kept = first.len();
        for (k, line) in lines.enumerate() {
            let number = k + 2;
            if !line.ends_with('\n') {
                // The last line, cut by a crash: that episode runs again.
                break;
            }
            let bad = |what: String| JournalError::BadLine { path: shown.clone(), line: number, what };
            let value = sealed::open(line.trim_end()).map_err(|e| bad(e.to_string()))?;
            let e: Entry = serde_json::from_value(value).map_err(|e| bad(format!("not a journal entry: {e}")))?;
            if e.fingerprint != identity.part {
                return Err(bad(format!(
                    "`fingerprint` {} is another run's (this run is {})",
                    short(&e.fingerprint),
                    short(&identity.part)
                )));
            }
            if !positions.contains(&e.position) {
                return Err(bad(format!("`position` {} is not one this run runs", e.position)));
            }
            let expected = identity.id_at(e.position).unwrap_or_default();
            if e.id != expected || e.result.id != expected {
                return Err(bad(format!("`id` {} is not the run's episode at position {} ({expected})", e.result.id, e.position)));
            }
            if e.result.policy != cfg.agent.policy {
                return Err(bad(format!("`result.policy` {} is not this run's {}", e.result.policy, cfg.agent.policy)));
            }
            if done.insert(e.position, e.result).is_some() {
                return Err(bad(format!("`position` {} is journaled twice", e.position)));
            }
            kept += line.len();
        }
        let file = std::fs::OpenOptions::new().write(true).open(path).map_err(io)?;
        // A torn last line is cut off, so the next entry starts on a line of its own.
        file.set_len(kept as u64).map_err(io)?;
        let file = std::fs::OpenOptions::new().append(true).open(path).map_err(io)?;
        Ok(Journal { path: path.to_path_buf(), identity: identity.clone(), done, file: Mutex::new(file) })
    }

    /// The result recorded for the `i`-th episode this run runs, if it finished.
    pub fn done(&self, i: usize) -> Option<&EpisodeResult> {
        self.identity.positions.get(i).and_then(|p| self.done.get(p))
    }

    pub fn finished(&self) -> usize {
        self.done.len()
    }

    /// Appends the `i`-th episode this run runs, finished, durably, before the run goes on.
    pub fn append(&self, i: usize, result: &EpisodeResult) -> Result<(), JournalError> {
        let io = |source| JournalError::Io { path: self.path.display().to_string(), source };
        let position = *self.identity.positions.get(i).ok_or_else(|| io(std::io::Error::other("an episode outside the run")))?;
        let entry = Entry { fingerprint: self.identity.part.clone(), position, id: result.id.clone(), result: result.clone() };
        let line = sealed::seal_line(&entry).map_err(|e| io(std::io::Error::other(e)))?;
        let mut f = self.file.lock().unwrap_or_else(|p| p.into_inner());
        f.write_all(format!("{line}\n").as_bytes()).and_then(|_| f.flush()).and_then(|_| f.sync_data()).map_err(io)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// What makes a journal's run another than this one, in words.
fn what_differs(opening: &Opening, cfg: &RunConfig, episode_set: &str, identity: &RunIdentity) -> String {
    let show = |s: Option<Shard>| s.map_or("none".to_string(), |s| format!("{}/{}", s.index, s.count));
    if opening.shard != identity.shard {
        return format!("the shard differs: the journal's is {}, this run's {}", show(opening.shard), show(identity.shard));
    }
    if opening.episode_set != episode_set {
        return format!("the episode set differs: the journal's is {}, this run's {episode_set}", opening.episode_set);
    }
    if opening.config != *cfg {
        let (a, b) = (serde_json::to_value(&opening.config).unwrap_or_default(), serde_json::to_value(cfg).unwrap_or_default());
        let mut diffs = Vec::new();
        crate::oracle::key::leaf_diff("config", &a, &b, &mut diffs);
        return match diffs.first() {
            Some(d) => format!("the configuration differs: {} is {} in the journal, {} in this run", d.field, d.recorded, d.now),
            None => "the configuration differs".into(),
        };
    }
    format!(
        "its fingerprint {} is not this run's {}: the episodes of the set, or histnav's results version, differ",
        short(&opening.fingerprint),
        short(&identity.part)
    )
}

/// The process's stop flag (SIGINT, SIGTERM): episode sets take no new episode from then
/// on; those running finish and are journaled, except one whose live request the stop cut
/// short, which runs again on `--resume`. It lives with the oracles' waits
/// ([`crate::oracle::wait::STOP`]) so a request in flight can see it.
pub use crate::oracle::wait::{stopping, STOP};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::episodes::EpisodeSet;

    #[test]
    fn a_torn_last_line_is_dropped_and_the_next_entry_starts_clean() {
        let d = std::env::temp_dir().join(format!("histnav-journal-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join("r.json.journal");
        let cfg = RunConfig::new(crate::core::agent::Policy::Fbe, Default::default(), &Default::default(), 0);
        let r = |id: &str| EpisodeResult {
            id: id.into(),
            scene_seed: 1,
            target: crate::task::Category::Bed,
            policy: crate::core::agent::Policy::Fbe,
            success: true,
            spl: 0.1 + 0.2,
            soft_spl: 1.0 / 3.0,
            steps: 7,
            path_length: 2.0f64.sqrt(),
            distance_to_goal: 0.0,
            geodesic_distance: std::f64::consts::PI,
            called_stop: true,
            vlm_queries: 0,
            vlm_parse: Default::default(),
            verifications_rejected: 0,
            fallbacks: 0,
            collisions: 0,
            vlm_errors: 0,
            env_metrics: Default::default(),
            env_error: None,
            oscillating_steps: 3,
            saw_target: Some(true),
            failure_cause: None,
            taken_for: None,
            exploration_exhausted: false,
            final_hash: "h".into(),
        };
        let set = EpisodeSet {
            source: "set".into(),
            episodes: ["a", "b", "c"]
                .iter()
                .map(|id| crate::eval::episodes::EpisodeSpec {
                    id: id.to_string(),
                    scene_seed: 1,
                    target: crate::task::Category::Bed,
                    start: Default::default(),
                    geodesic_distance: 1.0,
                    misplaced: None,
                })
                .collect(),
        };
        let id = RunIdentity::new(&cfg, &set, None);
        let j = Journal::create(&p, &cfg, "set", &id).unwrap();
        j.append(0, &r("a")).unwrap();
        j.append(2, &r("c")).unwrap();
        drop(j);
        // A crash mid-line.
        let mut f = std::fs::OpenOptions::new().append(true).open(&p).unwrap();
        f.write_all(b"{\"fingerprint\": \"x\", \"position\": 1, \"res").unwrap();
        drop(f);
        let j = Journal::resume(&p, &cfg, "set", &id, MAX_JOURNAL_BYTES).unwrap();
        assert_eq!((j.finished(), j.done(0), j.done(1).is_some()), (2, Some(&r("a")), false));
        j.append(1, &r("b")).unwrap();
        drop(j);
        let j = Journal::resume(&p, &cfg, "set", &id, MAX_JOURNAL_BYTES).unwrap();
        assert_eq!(j.finished(), 3);
        assert_eq!(j.done(2), Some(&r("c")), "floats round-trip exactly");
        let mut other = set.clone();
        other.source = "other".into();
        let other_id = RunIdentity::new(&cfg, &other, None);
        assert!(matches!(Journal::resume(&p, &cfg, "other", &other_id, MAX_JOURNAL_BYTES), Err(JournalError::OtherRun { .. })));
    }
}
