//! The segmenter boundary (Mobile-SAM in the paper): a segmenter turns a box prompt into
//! a pixel mask of the object in it. Implementations: Mobile-SAM over ONNX
//! ([`crate::oracle::onnx`]), the **simulated** one ([`crate::sim::oracles::segmenter`])
//! and trace replay.

use crate::oracle::frame::Frame;
use crate::oracle::OracleError;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// A binary mask at frame resolution, row-major, one byte (0/1) per pixel.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Mask {
    pub width: u32,
    pub height: u32,
    pub bits: Vec<u8>,
}

impl Mask {
    pub fn count(&self) -> usize {
        self.bits.iter().filter(|&&b| b != 0).count()
    }
}

pub trait Segmenter: Send {
    fn id(&self) -> &str;
    fn segment(&mut self, frame: &Arc<Frame>, bbox: [f32; 4]) -> Result<Mask, OracleError>;
    /// See [`crate::oracle::vlm::Vlm::is_simulated`].
    fn is_simulated(&self) -> bool {
        false
    }
}
