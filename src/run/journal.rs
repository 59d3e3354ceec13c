//! The run journal: each finished episode's result appended durably (written, flushed
//! and synced to disk) as it finishes, so a run that is killed, preempted or stopped
//! keeps every episode it finished, and `--resume` goes on from there.
//!
//! Format: JSON lines. The first line says what run the journal belongs to (the
//! configuration and the episode set); each further line is one finished episode, its
//! position in the set and its result. A torn last line (the process died while writing
//! it) is ignored. Floats round-trip exactly (serde_json's `float_roundtrip`), so results
//! rebuilt from a journal are the bytes an uninterrupted run writes.

use crate::eval::config::RunConfig;
use crate::eval::results::EpisodeResult;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

#[derive(Debug, Serialize, Deserialize)]
struct Opening {
    journal: u32,
    episode_set: String,
    config: RunConfig,
}

#[derive(Debug, Serialize, Deserialize)]
struct Entry {
    position: usize,
    id: String,
    result: EpisodeResult,
}

#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    #[error("journal {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("journal {path} belongs to another run ({what} differs): resume with the same command, or start afresh without --resume")]
    OtherRun { path: String, what: &'static str },
    #[error("journal {path} is not a histnav run journal: {message}")]
    NotAJournal { path: String, message: String },
}

/// An open journal: the results it holds, and the file new ones are appended to.
pub struct Journal {
    path: PathBuf,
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

    /// Starts a new journal at `path` (replacing one there) for this run.
    pub fn create(path: &Path, cfg: &RunConfig, episode_set: &str) -> Result<Journal, JournalError> {
        let io = |source| JournalError::Io { path: path.display().to_string(), source };
        let mut file = std::fs::File::create(path).map_err(io)?;
        let opening = Opening { journal: 1, episode_set: episode_set.to_string(), config: cfg.clone() };
        let line = serde_json::to_string(&opening).map_err(|e| io(std::io::Error::other(e)))?;
        writeln!(file, "{line}").and_then(|_| file.sync_data()).map_err(io)?;
        Ok(Journal { path: path.to_path_buf(), done: BTreeMap::new(), file: Mutex::new(file) })
    }

    /// Opens the journal at `path` to resume the run it belongs to: it must be this run's.
    pub fn resume(path: &Path, cfg: &RunConfig, episode_set: &str) -> Result<Journal, JournalError> {
        let shown = path.display().to_string();
        let io = |source| JournalError::Io { path: shown.clone(), source };
        let text = std::fs::read_to_string(path).map_err(io)?;
        let mut lines = text.split_inclusive('\n');
        let first = lines.next().unwrap_or("");
        let opening: Opening =
            serde_json::from_str(first).map_err(|e| JournalError::NotAJournal { path: shown.clone(), message: e.to_string() })?;
        if opening.episode_set != episode_set {
            return Err(JournalError::OtherRun { path: shown, what: "the episode set" });
        }
        if opening.config != *cfg {
            return Err(JournalError::OtherRun { path: shown, what: "the configuration" });
        }
        let mut done = BTreeMap::new();
        let mut kept = first.len();
        for line in lines {
            // Only whole lines count: a line cut by a crash has no newline, or no JSON.
            match serde_json::from_str::<Entry>(line.trim_end()) {
                Ok(e) if line.ends_with('\n') => {
                    done.insert(e.position, e.result);
                    kept += line.len();
                }
                _ => break,
            }
        }
        let file = std::fs::OpenOptions::new().write(true).open(path).map_err(io)?;
        // A torn last line is cut off, so the next entry starts on a line of its own.
        file.set_len(kept as u64).map_err(io)?;
        let file = std::fs::OpenOptions::new().append(true).open(path).map_err(io)?;
        Ok(Journal { path: path.to_path_buf(), done, file: Mutex::new(file) })
    }

    /// The result recorded for the episode at `position`, if it finished.
    pub fn done(&self, position: usize) -> Option<&EpisodeResult> {
        self.done.get(&position)
    }

    pub fn finished(&self) -> usize {
        self.done.len()
    }

    /// Appends a finished episode, durably, before the run goes on.
    pub fn append(&self, position: usize, result: &EpisodeResult) -> Result<(), JournalError> {
        let io = |source| JournalError::Io { path: self.path.display().to_string(), source };
        let line = serde_json::to_string(&Entry { position, id: result.id.clone(), result: result.clone() })
            .map_err(|e| io(std::io::Error::other(e)))?;
        let mut f = self.file.lock().unwrap_or_else(|p| p.into_inner());
        f.write_all(format!("{line}\n").as_bytes()).and_then(|_| f.flush()).and_then(|_| f.sync_data()).map_err(io)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Set when the process is asked to stop (SIGINT, SIGTERM): episode sets take no new
/// episode from then on; those running finish and are journaled.
pub static STOP: AtomicBool = AtomicBool::new(false);

/// Whether a stop was asked for.
pub fn stopping() -> bool {
    STOP.load(Ordering::Relaxed)
}

#[cfg(test)]
mod tests {
    use super::*;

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
            final_hash: "h".into(),
        };
        let j = Journal::create(&p, &cfg, "set").unwrap();
        j.append(0, &r("a")).unwrap();
        j.append(2, &r("c")).unwrap();
        drop(j);
        // A crash mid-line.
        let mut f = std::fs::OpenOptions::new().append(true).open(&p).unwrap();
        f.write_all(b"{\"position\": 1, \"id\": \"b\", \"res").unwrap();
        drop(f);
        let j = Journal::resume(&p, &cfg, "set").unwrap();
        assert_eq!((j.finished(), j.done(0), j.done(1).is_some()), (2, Some(&r("a")), false));
        j.append(1, &r("b")).unwrap();
        drop(j);
        let j = Journal::resume(&p, &cfg, "set").unwrap();
        assert_eq!(j.finished(), 3);
        assert_eq!(j.done(2), Some(&r("c")), "floats round-trip exactly");
        assert!(matches!(Journal::resume(&p, &cfg, "other"), Err(JournalError::OtherRun { .. })));
    }
}
