//! The oracles of a pure replay: stand-ins that answer to the ids the trace recorded
//! (request keys name them) and are never called — the replay layer answers every request
//! from the trace, or the replay diverges.

use crate::eval::config::RunConfig;
use crate::oracle::detector::{Detection, Detector};
use crate::oracle::frame::Frame;
use crate::oracle::pointnav::{PointNavAnswer, PointNavPolicy, PointNavRequest};
use crate::oracle::segmenter::{Mask, Segmenter};
use crate::oracle::vlm::{Vlm, VlmError, VlmReply, VlmRequest};
use crate::oracle::{OracleError, OracleKind, Oracles};
use crate::run::Trace;
use crate::sim::oracles::{SIM_DETECTOR_ID, SIM_SEGMENTER_ID, SIM_VLM_MODEL};
use std::sync::Arc;

/// An oracle of a pure replay: it answers to the id the trace recorded (request keys name
/// it) and is never called — the replay layer answers everything or diverges.
pub(super) struct Stand {
    id: String,
}

fn not_called() -> OracleError {
    OracleError::Unavailable("a replay calls no oracle".into())
}

impl Vlm for Stand {
    fn model(&self) -> &str {
        &self.id
    }
    fn is_simulated(&self) -> bool {
        true
    }
    fn query(&mut self, _: &VlmRequest) -> Result<VlmReply, VlmError> {
        Err(VlmError::Recorded(not_called().to_string()))
    }
}

impl Detector for Stand {
    fn id(&self) -> &str {
        &self.id
    }
    fn is_simulated(&self) -> bool {
        true
    }
    fn detect(&mut self, _: &Arc<Frame>) -> Result<Vec<Detection>, OracleError> {
        Err(not_called())
    }
}

impl Segmenter for Stand {
    fn id(&self) -> &str {
        &self.id
    }
    fn is_simulated(&self) -> bool {
        true
    }
    fn segment(&mut self, _: &Arc<Frame>, _: [f32; 4]) -> Result<Mask, OracleError> {
        Err(not_called())
    }
}

impl PointNavPolicy for Stand {
    fn id(&self) -> &str {
        &self.id
    }
    fn is_simulated(&self) -> bool {
        true
    }
    fn act(&mut self, _: &PointNavRequest<'_>) -> Result<PointNavAnswer, OracleError> {
        Err(not_called())
    }
}

/// The stand-in oracles of a pure replay, under the trace's recorded ids.
pub(super) struct RecordedIds {
    vlm: Stand,
    detector: Stand,
    segmenter: Stand,
    pointnav: Stand,
}

impl RecordedIds {
    pub(super) fn of(trace: &Trace) -> Self {
        let id = |kind, fallback: &str| Stand { id: recorded_model(trace, kind, fallback) };
        RecordedIds {
            vlm: id(OracleKind::Vlm, SIM_VLM_MODEL),
            detector: id(OracleKind::Detector, SIM_DETECTOR_ID),
            segmenter: id(OracleKind::Segmenter, SIM_SEGMENTER_ID),
            pointnav: id(OracleKind::PointNav, "none-recorded"),
        }
    }

    /// As the recording's configuration had them (no VLM for a policy that uses none).
    pub(super) fn oracles(&mut self, cfg: &RunConfig) -> Oracles<'_> {
        Oracles {
            vlm: if cfg.agent.policy.uses_vlm() { Some(&mut self.vlm) } else { None },
            detector: &mut self.detector,
            segmenter: &mut self.segmenter,
            pointnav: if cfg.agent.learned_pointnav { Some(&mut self.pointnav) } else { None },
        }
    }
}

/// The model ids the trace's oracles answered as (from its requests).
fn recorded_model(trace: &Trace, oracle: OracleKind, fallback: &str) -> String {
    trace
        .oracles
        .iter()
        .find(|m| m.oracle == oracle)
        .and_then(|m| m.request.get("model"))
        .and_then(|v| v.as_str())
        .unwrap_or(fallback)
        .to_string()
}
