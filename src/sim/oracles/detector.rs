//! The **simulated** detector: it reads the frame's semantic image only: every visible instance
//! of a target category (and of a look-alike distractor) yields a candidate whose
//! confidence grows with the visible area and falls with distance beyond 3 m, plus seeded
//! noise; with a small probability the label is confused with a look-alike (chair ↔ sofa,
//! sofa ↔ bed, a sink or bathtub taken for a toilet, a cabinet for a tv). Noise is seeded
//! from the run seed and the frame's pixel hash, so the same frame gets the same answer.

use crate::math::normal;
use crate::oracle::detector::{Detection, Detector};
use crate::oracle::frame::Frame;
use crate::oracle::OracleError;
use crate::sim::category::{ObjectClass, Semantic};
use crate::task::Category;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

pub const SIM_DETECTOR_ID: &str = "histnav-simulated-detector/1";

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SimDetectorConfig {
    pub noise: f64,
    pub confusion_rate: f64,
    /// Candidates below this confidence are not reported.
    pub min_confidence: f32,
    pub seed: u64,
}

impl Default for SimDetectorConfig {
    fn default() -> Self {
        SimDetectorConfig { noise: 0.04, confusion_rate: 0.05, min_confidence: 0.25, seed: 0 }
    }
}

pub struct SimulatedDetector {
    pub cfg: SimDetectorConfig,
}

/// The category a class may be mistaken for.
pub fn look_alike(class: ObjectClass) -> Option<Category> {
    match class {
        ObjectClass::Chair => Some(Category::Sofa),
        ObjectClass::Sofa => Some(Category::Bed),
        ObjectClass::Bed => Some(Category::Sofa),
        ObjectClass::Sink | ObjectClass::Bathtub => Some(Category::Toilet),
        ObjectClass::Cabinet => Some(Category::TvMonitor),
        _ => None,
    }
}

#[derive(Clone, Copy)]
struct Blob {
    instance: u16,
    class: ObjectClass,
    n: u32,
    bbox: [u32; 4],
    depth_sum: f64,
}

/// Per-instance pixel statistics of a semantic image, sorted by instance id.
fn blobs(frame: &Frame, sem: &[u32]) -> Vec<Blob> {
    let w = frame.width as usize;
    let mut out: Vec<Blob> = Vec::new();
    for (i, &code) in sem.iter().enumerate() {
        if let Semantic::Object { class, instance } = Semantic::decode(code) {
            let (u, v) = ((i % w) as u32, (i / w) as u32);
            let k = match out.binary_search_by_key(&instance, |b| b.instance) {
                Ok(k) => k,
                Err(k) => {
                    out.insert(k, Blob { instance, class, n: 0, bbox: [u, v, u, v], depth_sum: 0.0 });
                    k
                }
            };
            let b = &mut out[k];
            b.n += 1;
            b.bbox = [b.bbox[0].min(u), b.bbox[1].min(v), b.bbox[2].max(u), b.bbox[3].max(v)];
            b.depth_sum += frame.depth[i] as f64;
        }
    }
    out
}

impl Detector for SimulatedDetector {
    fn id(&self) -> &str {
        SIM_DETECTOR_ID
    }
    fn is_simulated(&self) -> bool {
        true
    }

    fn detect(&mut self, frame: &Arc<Frame>) -> Result<Vec<Detection>, OracleError> {
        let sem = frame
            .semantic
            .as_ref()
            .ok_or_else(|| OracleError::Unavailable("the simulated detector needs the frame's semantic image".into()))?;
        let mut seed = [0u8; 32];
        let px = frame.rgb_sha256();
        for (k, b) in seed.iter_mut().enumerate() {
            *b = px[k] ^ self.cfg.seed.to_le_bytes()[k % 8];
        }
        let mut rng = ChaCha8Rng::from_seed(seed);
        let total = frame.width as f64 * frame.height as f64;
        let mut out = Vec::new();
        for b in blobs(frame, sem) {
            let (category, scale) = match b.class.target() {
                Some(c) => {
                    if rng.random::<f64>() < self.cfg.confusion_rate {
                        match look_alike(b.class) {
                            Some(o) => (o, 0.9),
                            None => (c, 1.0),
                        }
                    } else {
                        (c, 1.0)
                    }
                }
                None => match look_alike(b.class) {
                    Some(o) if rng.random::<f64>() < self.cfg.confusion_rate * 2.0 => (o, 0.9),
                    _ => continue,
                },
            };
            let frac = b.n as f64 / total;
            let depth = b.depth_sum / b.n as f64;
            let sat = 1.0 - crate::math::exp(-frac / 0.004);
            let dist = if depth <= 3.0 { 1.0 } else { crate::math::exp(-(depth - 3.0) / 2.0) };
            let conf = (0.97 * sat * dist * scale + self.cfg.noise * normal(&mut rng)).clamp(0.0, 0.99) as f32;
            if conf >= self.cfg.min_confidence {
                let bb = b.bbox;
                out.push(Detection { category, confidence: conf, bbox: [bb[0] as f32, bb[1] as f32, bb[2] as f32, bb[3] as f32] });
            }
        }
        Ok(out)
    }
}
