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

#[cfg(test)]
mod tests {
    use super::detector::tests::frame;
    use super::*;
    use crate::oracle::detector::Detector;
    use crate::oracle::vlm::{SamplingParams, Vlm, VlmRequest};
    use crate::sim::appearance::Appearance;
    use crate::sim::category::ObjectClass;
    use crate::task::Category;

    /// Over 600 chairs seen whole: (chairs the detector calls a sofa, of those the ones the
    /// verifier then also calls a sofa).
    fn fooled(correlation: f64) -> (usize, usize) {
        let appearance = Appearance { correlation, seed: 11 };
        let mut detector =
            SimulatedDetector { cfg: SimDetectorConfig { noise: 0.0, confusion_rate: 0.1, appearance, ..Default::default() } };
        let mut vlm = SimulatedVlm::new(SimVlmConfig { malformed_rate: 0.0, verify_error: 0.1, appearance, ..Default::default() });
        let prompt = crate::core::prompt::Prompts::default().verify.render(Category::Sofa, None);
        let (mut confused, mut both) = (0, 0);
        for instance in 0..600u16 {
            let f = frame(ObjectClass::Chair, instance, [5, 5, 30, 28], 2.0);
            if !detector.detect(&f).unwrap().iter().any(|d| d.category == Category::Sofa) {
                continue;
            }
            confused += 1;
            let req = VlmRequest {
                model: SIM_VLM_MODEL.into(),
                prompt: prompt.clone(),
                template_sha256: "t".into(),
                images: vec![f],
                params: SamplingParams::default(),
            };
            if crate::oracle::vlm::parse::parse_verify(&vlm.query(&req).unwrap().text).answer == Some(true) {
                both += 1;
            }
        }
        (confused, both)
    }

    #[test]
    fn the_verifier_is_fooled_by_the_instances_the_detector_confuses_as_far_as_they_correlate() {
        let (c0, b0) = fooled(0.0);
        let (c1, b1) = fooled(1.0);
        // Each confuses about 10 % of the chairs either way.
        assert!((35..=90).contains(&c0) && (35..=90).contains(&c1), "{c0} {c1}");
        // Independent: the verifier catches about 90 % of the detector's mistakes; fully
        // correlated (equal rates): it catches none of them.
        assert!(b0 * 4 <= c0, "independent: {b0} of {c0} passed verification");
        assert_eq!(b1, c1, "correlated: {b1} of {c1} passed verification");
    }
}
