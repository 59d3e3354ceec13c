//! The oracles one agent step is lent.

use crate::oracle::detector::Detector;
use crate::oracle::pointnav::PointNavPolicy;
use crate::oracle::segmenter::Segmenter;
use crate::oracle::vlm::Vlm;

/// The oracles an agent step may consult. The VLM is absent for the FBE baseline; the
/// PointNav policy is present only when the agent is configured for a learned one.
pub struct Oracles<'a> {
    pub vlm: Option<&'a mut dyn Vlm>,
    pub detector: &'a mut dyn Detector,
    pub segmenter: &'a mut dyn Segmenter,
    pub pointnav: Option<&'a mut dyn PointNavPolicy>,
}

impl Oracles<'_> {
    /// The same oracles, lent for a shorter time.
    pub fn reborrow(&mut self) -> Oracles<'_> {
        Oracles {
            vlm: self.vlm.as_deref_mut().map(|v| v as &mut dyn Vlm),
            detector: &mut *self.detector,
            segmenter: &mut *self.segmenter,
            pointnav: self.pointnav.as_deref_mut().map(|p| p as &mut dyn PointNavPolicy),
        }
    }
}
