//! Cleared agent maps kept between the episodes a process runs: an episode's agent starts
//! on the maps a finished episode left ([`Agent::with_maps`]) instead of allocating and
//! zeroing 15 MB of map layers — ≈ 5 ms of CPU per episode at the default 1000×1000 map
//! (page faults and the allocator's zeroing), more than a short episode's steps cost and
//! the bulk of an episode's setup (docs/performance.md, the episodes section's "Session
//! 19").
//!
//! Exact: [`Agent::into_maps`] clears each layer where the episode wrote, and a cleared
//! map equals a new one in every cell (test `a_cleared_map_is_a_new_one` in
//! `core::agent`), so which episode's maps an agent gets — and whether it gets any — can
//! change nothing it decides. Bounded: at most [`KEPT`] sets wait here; the drive takes
//! one ([`agent`]) and whoever ends an episode may give its agent back ([`give_back`]).

use crate::core::agent::{AgentConfig, SpareMaps};
use crate::core::prompt::Prompts;
use crate::core::Agent;
use crate::oracle::env::CameraSpec;
use crate::task::Category;
use std::sync::{Arc, Mutex};

/// The most map sets kept waiting (each holds the pages its episodes touched).
pub const KEPT: usize = 64;

static SPARE: Mutex<Vec<SpareMaps>> = Mutex::new(Vec::new());

/// A new agent, on kept maps when there are some of its geometry.
pub fn agent(cfg: AgentConfig, target: Category, cam: CameraSpec, prompts: Arc<Prompts>) -> Agent {
    // A poisoned lock (a panic while pushing or popping) only costs the reuse.
    let spare = SPARE.lock().ok().and_then(|mut kept| kept.pop());
    Agent::with_maps(cfg, target, cam, prompts, spare)
}

/// Keeps a finished agent's maps, cleared, for a later episode (dropped when [`KEPT`]
/// sets wait already).
pub fn give_back(agent: Agent) {
    // Clearing happens outside the lock.
    let maps = agent.into_maps();
    if let Ok(mut kept) = SPARE.lock() {
        if kept.len() < KEPT {
            kept.push(maps);
        }
    }
}
