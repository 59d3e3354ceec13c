//! The VLM boundary: one request (image + rendered prompt + sampling parameters) in, one
//! reply text out.
//!
//! Implementations: the live OpenAI-compatible HTTP client ([`http`]), the **simulated**
//! VLM ([`crate::sim::oracles::vlm`], `--vlm sim`) and the trace replayer.

pub mod http;
pub mod parse;

use crate::oracle::env::Frame;
use crate::task::action::Action;
use crate::task::Category;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Sampling parameters, every one explicit (they are part of the request key).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SamplingParams {
    pub temperature: f32,
    pub top_p: f32,
    pub max_tokens: u32,
    pub seed: u64,
}

impl Default for SamplingParams {
    fn default() -> Self {
        SamplingParams { temperature: 0.0, top_p: 1.0, max_tokens: 256, seed: 0 }
    }
}

/// What the request asks, in structured form (the prompt text says the same in words).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "task")]
pub enum VlmTask {
    /// Listing 1: four direction scores. `history` is what was rendered into the prompt
    /// (empty for the no-history ablation).
    ActionScores { target: Category, history: Vec<Action> },
    /// Is the detection in `bbox` (pixels, x0 y0 x1 y1) really a `target`?
    Verify { target: Category, bbox: [f32; 4] },
}

#[derive(Debug, Clone)]
pub struct VlmRequest {
    pub model: String,
    pub task: VlmTask,
    /// The rendered prompt text.
    pub prompt: String,
    /// sha256 of the template the prompt was rendered from.
    pub template_sha256: String,
    pub image: Arc<Frame>,
    pub params: SamplingParams,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VlmReply {
    pub text: String,
}

#[derive(Debug, thiserror::Error)]
pub enum VlmError {
    #[error("the simulated VLM needs the frame's semantic image, which this environment does not provide")]
    NoSemantics,
    #[error("VLM at {endpoint}: {message}")]
    Failed { endpoint: String, message: String },
    /// Replay: the trace holds no answer to this request.
    #[error("{0}")]
    Divergence(Box<crate::oracle::Divergence>),
    /// Replay: the recorded call failed; this is its message, exactly as recorded.
    #[error("{0}")]
    Recorded(String),
}

pub trait Vlm: Send {
    /// The model id that goes into request keys.
    fn model(&self) -> &str;
    fn query(&mut self, req: &VlmRequest) -> Result<VlmReply, VlmError>;
    /// True for simulated oracles: they answer instantly and their recorded latency is 0,
    /// so recordings with simulated oracles are byte-identical.
    fn is_simulated(&self) -> bool {
        false
    }
}
