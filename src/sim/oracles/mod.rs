//! The **simulated** oracles, beside the simulated world whose perception stand-in (the
//! semantic image of a frame) they read: the VLM, the detector and the segmenter. Each
//! implements the boundary's trait like a live model does and is named as simulated in
//! its id; none reads hidden scene state.

pub mod detector;
pub mod segmenter;
pub mod vlm;

pub use detector::{SimDetectorConfig, SimulatedDetector, SIM_DETECTOR_ID};
pub use segmenter::{SimulatedSegmenter, SIM_SEGMENTER_ID};
pub use vlm::{SimVlmConfig, SimulatedVlm, SIM_VLM_MODEL};
