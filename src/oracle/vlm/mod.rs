//! The VLM boundary: one request (image + rendered prompt + sampling parameters) in, one
//! reply text out.
//!
//! Implementations: the live OpenAI-compatible HTTP client ([`http`]), the **simulated**
//! VLM ([`crate::sim::oracles::vlm`], `--vlm sim`) and the trace replayer.

pub mod http;
pub mod parse;

use crate::oracle::frame::Frame;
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

/// One VLM request: exactly what a live server is sent (model, prompt text, images,
/// sampling parameters; [`VlmRequest::wire`]) and the template's hash for the request key.
///
/// **Information parity** (docs/ARCHITECTURE.md, "The oracle boundary"): nothing
/// structured rides along. The target, the action history and the object to verify are
/// in the prompt text and the pixels, as the live model gets them; a simulated VLM reads
/// them from there (its only extra is the world's semantic stand-in for exactly the pixels
/// sent, in each image's `semantic`).
#[derive(Debug, Clone)]
pub struct VlmRequest {
    pub model: String,
    /// The rendered prompt text.
    pub prompt: String,
    /// sha256 of the template the prompt was rendered from.
    pub template_sha256: String,
    /// The images, in the order they are sent: the camera frame for action scores; for a
    /// verification the frame with the detection's box drawn on it and/or the crop around
    /// it (`--verify-image`). A VLM reads only their RGB.
    pub images: Vec<Arc<Frame>>,
    pub params: SamplingParams,
}

/// What goes over the wire to a live VLM: the HTTP client serializes exactly this, and
/// the simulated VLM answers from exactly this.
#[derive(Debug, Clone, Copy)]
pub struct WireRequest<'a> {
    pub model: &'a str,
    pub prompt: &'a str,
    pub images: &'a [Arc<Frame>],
    pub params: &'a SamplingParams,
}

impl VlmRequest {
    pub fn wire(&self) -> WireRequest<'_> {
        WireRequest { model: &self.model, prompt: &self.prompt, images: &self.images, params: &self.params }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VlmReply {
    pub text: String,
}

#[derive(Debug, thiserror::Error)]
pub enum VlmError {
    #[error("the simulated VLM needs the frame's semantic image, which this environment does not provide")]
    NoSemantics,
    #[error("the VLM request carries no image")]
    NoImage,
    #[error("VLM at {endpoint}: {message}")]
    Failed { endpoint: String, message: String },
    /// Replay: the trace holds no answer to this request.
    #[error("{0}")]
    Divergence(Box<crate::oracle::Divergence>),
    /// Replay: the recorded call failed; this is its message, exactly as recorded.
    #[error("{0}")]
    Recorded(String),
    /// A stop (SIGINT, SIGTERM) was asked for while the request was in flight: it was given
    /// up, and the episode ends without a result (it runs again on `--resume`).
    #[error("VLM at {endpoint}: the request was given up because a stop was asked for")]
    Stopped { endpoint: String },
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
