//! Replay: a trace re-run with the current code. One file per job, bottom-up:
//! - [`today`]: the configuration and prompts a trace is checked against (today's rebuild
//!   from its recorded options, or as recorded) and what changed since;
//! - `env`: the recorded environment ([`ReplayEnv`]), frames read ahead on a second thread;
//! - `stand`: the stand-in oracles of a pure replay, which are never called;
//! - [`verify`]: the replay driver, every step's state hash checked ([`replay_trace`]);
//! - [`review`]: a replay against today's configuration, a diverged episode continued;
//! - [`fill`]: a new trace recorded from an old one, only misses asked of the oracles.
//!
//! The answers themselves are [`crate::run::answers`]' (below the recorder, which fill
//! mode stands on too).
//!
//! Request matching: an oracle request is answered when its key (see
//! [`crate::oracle::key`]) equals a recorded request's key — exact match on every
//! determining field, nothing else. The environment is matched by position: the
//! observation of step i, and the action executed at step i must be the one the agent
//! asks for now.

mod env;
pub mod fill;
pub mod review;
mod stand;
pub mod today;
pub mod verify;

pub use crate::run::answers::{Answers, Misses, ReplayLayer};
pub use env::ReplayEnv;
pub use fill::{fill_into, fill_trace, FillError};
pub use review::{continue_episode, in_words, review_trace, Review, Reviewed};
pub use today::{Basis, Replaying};
pub use verify::{replay_trace, replay_trace_observed, results_by_policy, ReplayOutcome};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::oracle::OracleKind;
    use crate::run::read_trace;
    use crate::run::Trace;
    use std::path::Path;
    use std::sync::atomic::AtomicU32;

    fn shipped() -> Trace {
        read_trace(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/traces/builtin-2024-0019.full.mcap"))).unwrap()
    }

    #[test]
    fn a_key_recorded_twice_is_served_in_recorded_order() {
        // A call that failed and was asked again (the memo keeps only answers): the first
        // ask gets the failure, every later one the answer, as in the recording.
        let mut t = shipped();
        let i = t.oracles.iter().position(|m| m.oracle == OracleKind::Vlm && m.response.is_some()).unwrap();
        let mut failed = t.oracles[i].clone();
        failed.response = None;
        failed.error = Some("VLM at http://x: timed out".into());
        t.oracles.insert(i, failed);
        let step = AtomicU32::new(0);
        let answers = Answers::new(&t, &step);
        let key = t.oracles[i].key.clone();
        assert_eq!(answers.lookup(&key).unwrap().unwrap_err().to_string(), "VLM at http://x: timed out");
        let reply = answers.lookup(&key).unwrap().unwrap();
        assert_eq!(Some(reply), t.blob(t.oracles[i + 1].response.as_ref().unwrap()));
        assert!(answers.lookup(&key).unwrap().is_ok());
    }
}
