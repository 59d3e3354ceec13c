//! The **simulated** segmenter: it takes the instance with the most pixels inside the box
//! from the semantic image, and flips pixels on its boundary with a seeded probability
//! (boundary noise), as a real mask's edges are never exact.

use crate::oracle::frame::Frame;
use crate::oracle::segmenter::{Mask, Segmenter};
use crate::oracle::OracleError;
use crate::sim::category::Semantic;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

pub const SIM_SEGMENTER_ID: &str = "histnav-simulated-segmenter/1";

pub struct SimulatedSegmenter {
    pub boundary_flip: f64,
    pub seed: u64,
}

impl Default for SimulatedSegmenter {
    fn default() -> Self {
        SimulatedSegmenter { boundary_flip: 0.25, seed: 0 }
    }
}

impl Segmenter for SimulatedSegmenter {
    fn id(&self) -> &str {
        SIM_SEGMENTER_ID
    }
    fn is_simulated(&self) -> bool {
        true
    }

    fn segment(&mut self, frame: &Arc<Frame>, bbox: [f32; 4]) -> Result<Mask, OracleError> {
        let sem = frame
            .semantic
            .as_ref()
            .ok_or_else(|| OracleError::Unavailable("the simulated segmenter needs the frame's semantic image".into()))?;
        let (w, h) = (frame.width as usize, frame.height as usize);
        let clamp = |v: f32, hi: usize| (v.max(0.0) as usize).min(hi.saturating_sub(1));
        let (u0, v0, u1, v1) = (clamp(bbox[0], w), clamp(bbox[1], h), clamp(bbox[2], w), clamp(bbox[3], h));
        // The dominant object instance in the box (ties → lower code).
        let mut counts: Vec<(u32, u32)> = Vec::new();
        for v in v0..=v1 {
            for u in u0..=u1 {
                let code = sem[v * w + u];
                if matches!(Semantic::decode(code), Semantic::Object { .. }) {
                    match counts.binary_search_by_key(&code, |c| c.0) {
                        Ok(i) => counts[i].1 += 1,
                        Err(i) => counts.insert(i, (code, 1)),
                    }
                }
            }
        }
        let mut bits = vec![0u8; w * h];
        let Some(&(code, _)) = counts.iter().max_by(|a, b| a.1.cmp(&b.1).then(b.0.cmp(&a.0))) else {
            return Ok(Mask { width: w as u32, height: h as u32, bits });
        };
        for v in v0..=v1 {
            for u in u0..=u1 {
                if sem[v * w + u] == code {
                    bits[v * w + u] = 1;
                }
            }
        }
        let mut seed = [0u8; 32];
        let px = frame.rgb_sha256();
        for (k, b) in seed.iter_mut().enumerate() {
            *b = px[k] ^ self.seed.to_le_bytes()[k % 8] ^ 0x5a;
        }
        let mut rng = ChaCha8Rng::from_seed(seed);
        let orig = bits.clone();
        for v in v0..=v1 {
            for u in u0..=u1 {
                let i = v * w + u;
                let boundary = [(u > 0).then(|| i - 1), (u + 1 < w).then(|| i + 1), (v > 0).then(|| i - w), (v + 1 < h).then(|| i + w)]
                    .iter()
                    .flatten()
                    .any(|&k| orig[k] != orig[i]);
                if boundary && rng.random::<f64>() < self.boundary_flip {
                    bits[i] ^= 1;
                }
            }
        }
        Ok(Mask { width: w as u32, height: h as u32, bits })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::category::ObjectClass;
    use crate::sim::oracles::detector::tests::frame;

    #[test]
    fn depth_which_a_live_segmenter_is_not_sent_cannot_change_a_mask() {
        let bbox = [4.0, 4.0, 22.0, 26.0];
        let a = SimulatedSegmenter::default().segment(&frame(ObjectClass::Sofa, 2, [5, 5, 20, 25], 1.0), bbox).unwrap();
        let b = SimulatedSegmenter::default().segment(&frame(ObjectClass::Sofa, 2, [5, 5, 20, 25], 4.5), bbox).unwrap();
        assert_eq!(a.bits, b.bits);
        assert!(a.bits.iter().filter(|&&b| b == 1).count() > 200, "the mask covers the sofa");
    }
}
