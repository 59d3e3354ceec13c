//! The detector boundary: a detector maps a frame to target-category detections (box in
//! pixels, confidence). Implementations: the YOLO ONNX detector ([`crate::oracle::onnx`]),
//! the **simulated** one ([`crate::sim::oracles::detector`]) and trace replay.

use crate::oracle::frame::Frame;
use crate::oracle::OracleError;
use crate::task::Category;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    pub category: Category,
    pub confidence: f32,
    /// x0, y0, x1, y1 in pixels (inclusive).
    pub bbox: [f32; 4],
}

pub trait Detector: Send {
    fn id(&self) -> &str;
    fn detect(&mut self, frame: &Arc<Frame>) -> Result<Vec<Detection>, OracleError>;
    /// See [`crate::oracle::vlm::Vlm::is_simulated`].
    fn is_simulated(&self) -> bool {
        false
    }
}
