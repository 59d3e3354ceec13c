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

mod bundle;
pub mod detector;
pub mod divergence;
pub mod env;
mod error;
pub mod frame;
pub mod key;
mod kind;
pub mod layer;
pub mod memo;
pub mod onnx;
pub mod pointnav;
pub mod segmenter;
pub mod vlm;
pub mod wait;

pub use bundle::Oracles;
pub use divergence::{Divergence, DivergenceKind, EpisodeDivergence, FieldDiff};
pub use error::OracleError;
pub use kind::OracleKind;
