//! The oracle boundary (docs/ARCHITECTURE.md): every nondeterministic or expensive
//! answer the agent depends on crosses one of these traits — [`env::Env`], [`vlm::Vlm`],
//! [`detector::Detector`], [`segmenter::Segmenter`], [`pointnav::PointNavPolicy`]. Live
//! implementations (HTTP, ONNX), the simulated ones (in `sim`) and trace replayers
//! implement the same traits; the agent core cannot tell them apart.
//!
//! The boundary owns what describes a crossing: the request keys ([`key`]), the
//! [`OracleKind`] of each oracle, and the [`Divergence`] a replay reports when a crossing
//! differs from the recorded one. Memo, recording and replay are [`layer::Layer`]s around
//! the oracle traits: one hook, one generic adapter per trait.

pub mod detector;
pub mod divergence;
pub mod env;
pub mod key;
pub mod layer;
pub mod memo;
pub mod onnx;
pub mod pointnav;
pub mod segmenter;
pub mod vlm;
pub mod wait;

pub use divergence::{Divergence, DivergenceKind, EpisodeDivergence, FieldDiff};

/// The oracles behind the boundary's traits (the environment is matched by position, not
/// by key, and is not one of them). Serialized as the name traces and request keys use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize)]
pub enum OracleKind {
    #[serde(rename = "vlm")]
    Vlm,
    #[serde(rename = "detector")]
    Detector,
    #[serde(rename = "segmenter")]
    Segmenter,
    #[serde(rename = "pointnav")]
    PointNav,
}

impl OracleKind {
    pub const ALL: [OracleKind; 4] = [OracleKind::Vlm, OracleKind::Detector, OracleKind::Segmenter, OracleKind::PointNav];
    pub fn as_str(self) -> &'static str {
        match self {
            OracleKind::Vlm => "vlm",
            OracleKind::Detector => "detector",
            OracleKind::Segmenter => "segmenter",
            OracleKind::PointNav => "pointnav",
        }
    }
    /// Position in [`OracleKind::ALL`] (per-oracle counters are arrays indexed by it).
    pub fn index(self) -> usize {
        self as usize
    }
}

impl std::fmt::Display for OracleKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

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

/// The oracles an agent step may consult. The VLM is absent for the FBE baseline; the
/// PointNav policy is present only when the agent is configured for a learned one.
pub struct Oracles<'a> {
    pub vlm: Option<&'a mut dyn vlm::Vlm>,
    pub detector: &'a mut dyn detector::Detector,
    pub segmenter: &'a mut dyn segmenter::Segmenter,
    pub pointnav: Option<&'a mut dyn pointnav::PointNavPolicy>,
}

impl Oracles<'_> {
    /// The same oracles, lent for a shorter time.
    pub fn reborrow(&mut self) -> Oracles<'_> {
        Oracles {
            vlm: self.vlm.as_deref_mut().map(|v| v as &mut dyn vlm::Vlm),
            detector: &mut *self.detector,
            segmenter: &mut *self.segmenter,
            pointnav: self.pointnav.as_deref_mut().map(|p| p as &mut dyn pointnav::PointNavPolicy),
        }
    }
}
