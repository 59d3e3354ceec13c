//! The oracle boundary (DESIGN.md §1): every nondeterministic or expensive answer the
//! agent depends on crosses one of these traits — [`env::Env`], [`vlm::Vlm`],
//! [`detector::Detector`], [`segmenter::Segmenter`], [`pointnav::PointNavPolicy`]. Live implementations, simulated ones
//! and trace replayers implement the same traits; the agent core cannot tell them apart.

pub mod detector;
pub mod env;
pub mod memo;
pub mod onnx;
pub mod pointnav;
pub mod segmenter;
pub mod vlm;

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
    Divergence(Box<crate::trace::Divergence>),
}

/// The oracles an agent step may consult. The VLM is absent for the FBE baseline; the
/// PointNav policy is present only when the agent is configured for a learned one.
pub struct Oracles<'a> {
    pub vlm: Option<&'a mut dyn vlm::Vlm>,
    pub detector: &'a mut dyn detector::Detector,
    pub segmenter: &'a mut dyn segmenter::Segmenter,
    pub pointnav: Option<&'a mut dyn pointnav::PointNavPolicy>,
}
