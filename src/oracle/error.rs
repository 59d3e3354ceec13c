//! What an oracle call can fail with, whatever the oracle.

use crate::oracle::divergence::Divergence;
use crate::oracle::vlm;

#[derive(Debug, thiserror::Error)]
pub enum OracleError {
    #[error("oracle unavailable: {0}")]
    Unavailable(String),
    #[error("{oracle} failed: {message}")]
    Failed { oracle: String, message: String },
    #[error(transparent)]
    Vlm(#[from] vlm::VlmError),
    /// Replay: the trace holds no answer to this request.
    #[error("{0}")]
    Divergence(Box<Divergence>),
}
