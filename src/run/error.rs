//! What can stop an episode or a set of them, as one error: the agent's, the env's, a
//! picture that cannot be written, a divergence from a trace, the trace or the journal
//! file, or a stop asked for — each naming the episode it happened in.

use crate::core::agent::AgentError;
use crate::oracle::env::EnvError;
use crate::oracle::vlm::VlmError;
use crate::oracle::{Divergence, OracleError};

/// An episode's or a run's failure.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("episode {id}: {source}")]
    Agent { id: String, source: AgentError },
    #[error("episode {id}: {source}")]
    Env { id: String, source: EnvError },
    #[error("episode {id}: cannot write its picture: {message}")]
    Render { id: String, message: String },
    #[error("{0}")]
    Diverged(Box<Divergence>),
    #[error(transparent)]
    Trace(#[from] crate::trace::TraceError),
    #[error(transparent)]
    Journal(#[from] crate::run::journal::JournalError),
    /// A stop was asked for (SIGINT, SIGTERM): `done` of `total` episodes finished.
    #[error("stopped: {done} of {total} episodes finished")]
    Stopped { done: usize, total: usize },
}

impl RunError {
    /// The divergence behind this error, however deep it is wrapped.
    pub fn divergence(&self) -> Option<&Divergence> {
        match self {
            RunError::Diverged(d) => Some(d),
            RunError::Env { source: EnvError::Divergence(d), .. } => Some(d),
            RunError::Agent {
                source: AgentError::Oracle { source: OracleError::Divergence(d) | OracleError::Vlm(VlmError::Divergence(d)), .. },
                ..
            } => Some(d),
            _ => None,
        }
    }
}
