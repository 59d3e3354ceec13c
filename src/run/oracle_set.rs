//! The oracles a run configuration names: the VLM (simulated or HTTP), the detector and
//! segmenter (simulated or ONNX), and the learned PointNav policy when there is one.

use crate::core::agent::AgentError;
use crate::eval::config::{RunConfig, VlmSpec};
use crate::oracle::detector::Detector;
use crate::oracle::pointnav::PointNavPolicy;
use crate::oracle::segmenter::Segmenter;
use crate::oracle::vlm::http::{HttpVlm, InFlight};
use crate::oracle::vlm::Vlm;
use crate::oracle::{OracleError, OracleKind, Oracles};
use crate::run::RunError;
use crate::sim::appearance::Appearance;
use crate::sim::oracles::{SimDetectorConfig, SimVlmConfig, SimulatedDetector, SimulatedSegmenter, SimulatedVlm};
use std::path::Path;
use std::sync::Arc;

/// The seed of one seeded component of an episode, derived from the run seed and the
/// episode id (never from execution order). The simulated oracles' labels are their
/// [`OracleKind`] names; changing a label changes every recording.
pub fn component_seed(cfg: &RunConfig, episode_id: &str, label: &str) -> u64 {
    use rand::RngCore;
    crate::math::derived_rng(cfg.seed, &format!("{episode_id}/{label}")).next_u64()
}

/// Every HTTP VLM client of this process shares one in-flight limit.
fn in_flight() -> Arc<InFlight> {
    static SHARED: std::sync::OnceLock<Arc<InFlight>> = std::sync::OnceLock::new();
    Arc::clone(SHARED.get_or_init(|| Arc::new(InFlight::default())))
}

/// The oracles of an episode, as configured.
pub struct OracleSet {
    pub vlm: Box<dyn Vlm>,
    pub detector: Box<dyn Detector>,
    pub segmenter: Box<dyn Segmenter>,
    pub pointnav: Option<Box<dyn PointNavPolicy>>,
}

impl OracleSet {
    pub fn new(cfg: &RunConfig, episode_id: &str) -> Result<Self, RunError> {
        let seed = |label: &str| component_seed(cfg, episode_id, label);
        // One appearance per episode's world, read by both simulated oracles.
        let appearance = Appearance { correlation: cfg.perception_correlation, seed: seed("appearance") };
        let fail = |e: OracleError| RunError::Agent { id: episode_id.into(), source: AgentError::Oracle { step: 0, source: e } };
        let vlm: Box<dyn Vlm> = match &cfg.vlm {
            VlmSpec::Simulated(vcfg) => {
                Box::new(SimulatedVlm::new(SimVlmConfig { seed: seed(OracleKind::Vlm.as_str()), appearance, ..*vcfg }))
            }
            VlmSpec::Http(h) => Box::new(
                HttpVlm::new(h.clone(), crate::oracle::vlm::http::api_key(), seed("vlm-retry"), in_flight()).map_err(|e| fail(e.into()))?,
            ),
        };
        let detector: Box<dyn Detector> = match &cfg.detector_model {
            None => Box::new(SimulatedDetector {
                cfg: SimDetectorConfig { seed: seed(OracleKind::Detector.as_str()), appearance, ..cfg.detector },
            }),
            Some(path) => Box::new(crate::oracle::onnx::pool::detector(Path::new(path)).map_err(fail)?),
        };
        let segmenter: Box<dyn Segmenter> = match &cfg.segmenter_model {
            None => Box::new(SimulatedSegmenter { boundary_flip: cfg.segmenter_boundary_flip, seed: seed(OracleKind::Segmenter.as_str()) }),
            Some([enc, dec]) => Box::new(crate::oracle::onnx::pool::segmenter(Path::new(enc), Path::new(dec)).map_err(fail)?),
        };
        let pointnav: Option<Box<dyn PointNavPolicy>> = match &cfg.pointnav_model {
            None => None,
            Some(path) => Some(Box::new(crate::oracle::onnx::pool::pointnav(Path::new(path)).map_err(fail)?)),
        };
        Ok(OracleSet { vlm, detector, segmenter, pointnav })
    }

    /// The oracles as one agent borrows them (no VLM for a policy that uses none).
    pub fn borrow(&mut self, cfg: &RunConfig) -> Oracles<'_> {
        Oracles {
            vlm: if cfg.agent.policy.uses_vlm() { Some(self.vlm.as_mut()) } else { None },
            detector: self.detector.as_mut(),
            segmenter: self.segmenter.as_mut(),
            pointnav: self.pointnav.as_deref_mut().map(|p| p as &mut dyn PointNavPolicy),
        }
    }
}
