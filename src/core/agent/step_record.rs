//! What a step decided, as recorded: the [`StepRecord`] (in every trace), and the hash
//! chain that commits each step to everything before it.

use crate::oracle::detector::Detection;
use crate::oracle::vlm::parse::{ParseStatus, Scores};
use crate::task::Action;
use serde::{Deserialize, Serialize};
use sha2::Digest;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    Initialization,
    Exploration,
    GoalNavigation,
    Done,
}

/// Why the fallback replaced the navigator's action.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FallbackEvent {
    pub rule: String,
    pub reason: String,
    pub replaced: Action,
}

/// One VLM exchange, as the agent saw it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VlmExchange {
    pub task: String,
    pub reply: String,
    pub status: Option<ParseStatus>,
    pub scores: Option<Scores>,
    pub answer: Option<bool>,
    /// The failure, when the VLM call failed and `--on-vlm-error skip` went on without it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// Everything decided in one step, plus the state hash after it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    pub step: u32,
    pub phase: Phase,
    pub action: Action,
    pub collided: bool,
    pub goal: Option<[f64; 2]>,
    pub frontier: Option<u32>,
    pub frontiers: u32,
    pub vlm: Vec<VlmExchange>,
    pub detection: Option<Detection>,
    pub fallback: Option<FallbackEvent>,
    /// sha256 chain link after this step (hex).
    pub hash: String,
}

/// The canonical, hashed part of a step (keys in sorted order; docs/ARCHITECTURE.md,
/// "Determinism").
#[derive(Serialize)]
pub(super) struct StepDigest<'a> {
    pub action: Action,
    pub collided: bool,
    pub detection: &'a Option<Detection>,
    pub fallback: &'a Option<FallbackEvent>,
    pub frontier: Option<u32>,
    pub frontiers: u32,
    pub goal: Option<[f64; 2]>,
    pub phase: Phase,
    pub pose: [f64; 3],
    pub step: u32,
    pub vlm: &'a [VlmExchange],
}

/// The hash chain: each step's link is sha256(previous link ‖ the step's digest ‖ the
/// maps' change log), so two runs agree on a link only if they agree on every decision and
/// every map change up to it.
pub(super) struct HashLink {
    hash: [u8; 32],
    /// The digest's encoding, kept between steps (the step allocates nothing for it).
    buf: Vec<u8>,
}

impl HashLink {
    /// The chain's start: the configuration itself, so a config change shows in every link.
    pub fn start(config: &impl Serialize) -> Self {
        let mut hash = [0u8; 32];
        let mut h = sha2::Sha256::new();
        h.update(rmp_serde::to_vec_named(config).unwrap_or_default());
        hash.copy_from_slice(&h.finalize());
        HashLink { hash, buf: Vec::new() }
    }

    /// Links one step: its digest and the maps' changes since the last link.
    pub fn link(&mut self, digest: &StepDigest<'_>, changes: &[u8]) {
        let mut h = sha2::Sha256::new();
        h.update(self.hash);
        self.buf.clear();
        // Writing plain data into a Vec does not fail; if it ever did, the link hashes an
        // empty digest (as before), never panics.
        if rmp_serde::encode::write_named(&mut self.buf, digest).is_err() {
            self.buf.clear();
        }
        h.update(&self.buf);
        h.update(changes);
        self.hash.copy_from_slice(&h.finalize());
    }

    pub fn hex(&self) -> String {
        hex::encode(self.hash)
    }
}
