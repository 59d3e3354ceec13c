//! The **simulated** detector: it reads the frame's semantic image only — the perception
//! stand-in for the RGB pixels a live detector is sent, never depth (information parity,
//! docs/ARCHITECTURE.md). Every visible instance of a target category (and of a look-alike
//! distractor) yields a candidate whose confidence grows with the visible area and falls
//! with its apparent size, as a real detector's recall falls for small objects: below a
//! fifth of the image's height ([`FULL_EXTENT`], a 0.75 m object about 3 m away with the
//! default camera) it falls with the square of the extent. Plus seeded noise. With a
//! small probability the label is confused with a look-alike (chair ↔ sofa, sofa ↔ bed, a
//! sink or bathtub taken for a toilet, a cabinet for a tv); which instances are confused
//! follows their appearance ([`crate::sim::appearance`]), which the simulated verifier
//! reads too. Noise is seeded from the run seed and the frame's pixel hash, so the same
//! frame gets the same answer.

use crate::math::normal;
use crate::oracle::detector::{Detection, Detector};
use crate::oracle::frame::Frame;
use crate::oracle::OracleError;
use crate::sim::appearance::Appearance;
use crate::sim::category::{ObjectClass, Semantic};
use crate::task::Category;
use rand::SeedableRng;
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
    /// Set per episode from the run configuration's `perception_correlation`, not
    /// recorded here.
    #[serde(skip)]
    pub appearance: Appearance,
}

impl Default for SimDetectorConfig {
    fn default() -> Self {
        SimDetectorConfig { noise: 0.04, confusion_rate: 0.05, min_confidence: 0.25, seed: 0, appearance: Appearance::default() }
    }
}

/// The apparent extent (the box's larger side over the image's height) at and above which
/// size no longer lowers a detection's confidence.
pub const FULL_EXTENT: f64 = 0.2;

/// How apparent size scales a confidence: 1 from [`FULL_EXTENT`] up, its square below.
pub fn size_factor(extent: f64) -> f64 {
    let x = (extent / FULL_EXTENT).min(1.0);
    x * x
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
    code: u32,
    instance: u16,
    class: ObjectClass,
    n: u32,
    bbox: [u32; 4],
}

/// Per-instance pixel statistics of a semantic image, sorted by instance id.
///
/// A row of the image is mostly runs of one surface, so the scan goes row by row (no
/// division for a pixel's column and row), passes a span of [`SPAN`] pixels with no
/// object pixel after one test of their kinds, looks at a pixel's kind before decoding it,
/// and adds a pixel with the code of the object pixel before it to that pixel's blob
/// without searching: a code decodes to one instance, and the blob a code went to stays
/// where it is until a blob is inserted, which only a new code does. The statistics are
/// the per-pixel scan's (`the_run_scan_is_the_per_pixel_scan`).
fn blobs(frame: &Frame, sem: &[u32]) -> Vec<Blob> {
    let w = frame.width as usize;
    let mut out: Vec<Blob> = Vec::new();
    if w == 0 {
        return out;
    }
    // The last object pixel's code and its blob's index.
    let mut last: Option<(u32, usize)> = None;
    for (v, row) in sem.chunks(w).enumerate() {
        let v = v as u32;
        for (s, span) in row.chunks(SPAN).enumerate() {
            // Most spans hold no object pixel: one test of the whole span (a fold the
            // compiler vectorises) passes them; a span that holds one is scanned in order.
            if !span.iter().fold(false, |any, &code| any | Semantic::is_object_code(code)) {
                continue;
            }
            for (i, &code) in span.iter().enumerate() {
                if !Semantic::is_object_code(code) {
                    continue;
                }
                let u = (s * SPAN + i) as u32;
                let k = match last {
                    Some((c, k)) if c == code => k,
                    _ => {
                        let Semantic::Object { class, instance } = Semantic::decode(code) else {
                            continue;
                        };
                        let k = match out.binary_search_by_key(&instance, |b| b.instance) {
                            Ok(k) => k,
                            Err(k) => {
                                out.insert(k, Blob { code, instance, class, n: 0, bbox: [u, v, u, v] });
                                k
                            }
                        };
                        last = Some((code, k));
                        k
                    }
                };
                let b = &mut out[k];
                b.n += 1;
                b.bbox = [b.bbox[0].min(u), b.bbox[1].min(v), b.bbox[2].max(u), b.bbox[3].max(v)];
            }
        }
    }
    out
}

/// The pixels [`blobs`] tests at once for an object.
const SPAN: usize = 16;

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
        let app = self.cfg.appearance;
        for b in blobs(frame, sem) {
            // A look-alike's label when the instance's draw falls below the rate: a
            // distractor is taken for a target twice as often as a target is mislabelled.
            let mistaken =
                |rng: &mut ChaCha8Rng, rate: f64| look_alike(b.class).filter(|&o| app.draw(b.code, o, rng) < rate).map(|o| (o, 0.9));
            let (category, scale) = match b.class.target() {
                Some(c) => mistaken(&mut rng, self.cfg.confusion_rate).unwrap_or((c, 1.0)),
                None => match mistaken(&mut rng, self.cfg.confusion_rate * 2.0) {
                    Some(m) => m,
                    None => continue,
                },
            };
            let frac = b.n as f64 / total;
            let sat = 1.0 - crate::math::exp(-frac / 0.004);
            let [u0, v0, u1, v1] = b.bbox;
            let extent = (u1 - u0 + 1).max(v1 - v0 + 1) as f64 / frame.height as f64;
            let conf = (0.97 * sat * size_factor(extent) * scale + self.cfg.noise * normal(&mut rng)).clamp(0.0, 0.99) as f32;
            if conf >= self.cfg.min_confidence {
                let bb = b.bbox;
                out.push(Detection { category, confidence: conf, bbox: [bb[0] as f32, bb[1] as f32, bb[2] as f32, bb[3] as f32] });
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A 40×30 frame of wall with one `class` instance filling the box `[u0, v0, u1, v1]`,
    /// every depth `depth`.
    pub(crate) fn frame(class: ObjectClass, instance: u16, bbox: [usize; 4], depth: f32) -> Arc<Frame> {
        let (w, h) = (40usize, 30usize);
        let mut f = Frame::blank(w as u32, h as u32);
        let wall = Semantic::Wall { room: crate::sim::category::RoomType::LivingRoom }.encode();
        let object = Semantic::Object { class, instance }.encode();
        let sem = f.semantic.as_mut().unwrap();
        for v in 0..h {
            for u in 0..w {
                let inside = (bbox[0]..=bbox[2]).contains(&u) && (bbox[1]..=bbox[3]).contains(&v);
                sem[v * w + u] = if inside { object } else { wall };
                // The pixels a live detector sees: the object in a colour of its own.
                f.rgb[(v * w + u) * 3] = if inside { 200 } else { 90 };
            }
        }
        // Instances differ in their pixels too (the noise is seeded from them).
        f.rgb[1..3].copy_from_slice(&instance.to_le_bytes());
        f.depth.iter_mut().for_each(|d| *d = depth);
        Arc::new(f)
    }

    /// A w×h semantic image of runs (a palette index and a length each), the runs repeated
    /// until it is full (the scans' tests here and the simulated VLM's).
    pub(crate) fn image_of_runs(w: usize, h: usize, palette: &[u32], runs: impl Iterator<Item = (usize, usize)> + Clone) -> Vec<u32> {
        let mut sem = Vec::with_capacity(w * h);
        for (code, len) in runs.cycle() {
            if sem.len() >= w * h {
                break;
            }
            sem.extend(std::iter::repeat_n(palette[code], len));
        }
        sem.truncate(w * h);
        sem
    }

    /// The scan as it was: every pixel decoded, its column and row by division, its blob
    /// searched — the reference `blobs` is pinned to.
    fn blobs_per_pixel(frame: &Frame, sem: &[u32]) -> Vec<Blob> {
        let w = frame.width as usize;
        let mut out: Vec<Blob> = Vec::new();
        for (i, &code) in sem.iter().enumerate() {
            if let Semantic::Object { class, instance } = Semantic::decode(code) {
                let (u, v) = ((i % w) as u32, (i / w) as u32);
                let k = match out.binary_search_by_key(&instance, |b| b.instance) {
                    Ok(k) => k,
                    Err(k) => {
                        out.insert(k, Blob { code, instance, class, n: 0, bbox: [u, v, u, v] });
                        k
                    }
                };
                let b = &mut out[k];
                b.n += 1;
                b.bbox = [b.bbox[0].min(u), b.bbox[1].min(v), b.bbox[2].max(u), b.bbox[3].max(v)];
            }
        }
        out
    }

    proptest::proptest! {
        // Random semantic images made of horizontal runs: objects of a few instances (one
        // instance under two classes too), walls, floors, and codes of kind 1 whose class
        // is unknown (they decode to nothing).
        #[test]
        fn the_run_scan_is_the_per_pixel_scan(
            w in 1usize..40,
            h in 1usize..30,
            runs in proptest::collection::vec((0usize..12, 1usize..30), 1..80),
        ) {
            let codes = [
                Semantic::Object { class: ObjectClass::Chair, instance: 3 }.encode(),
                Semantic::Object { class: ObjectClass::Sofa, instance: 3 }.encode(),
                Semantic::Object { class: ObjectClass::Bed, instance: 9 }.encode(),
                Semantic::Object { class: ObjectClass::Toilet, instance: 1 }.encode(),
                Semantic::Object { class: ObjectClass::Cabinet, instance: 40 }.encode(),
                Semantic::Object { class: ObjectClass::Sink, instance: 7 }.encode(),
                (1 << 24) | (0xfe << 16) | 5,
                Semantic::Wall { room: crate::sim::category::RoomType::Kitchen }.encode(),
                Semantic::Floor { room: crate::sim::category::RoomType::Bedroom }.encode(),
                Semantic::Ceiling.encode(),
                Semantic::Void.encode(),
                Semantic::Object { class: ObjectClass::Chair, instance: 2 }.encode(),
            ];
            let mut f = Frame::blank(w as u32, h as u32);
            let sem = image_of_runs(w, h, &codes, runs.iter().copied());
            f.semantic = Some(sem.clone());
            let key = |b: &Blob| (b.code, b.instance, b.class, b.n, b.bbox);
            let fast: Vec<_> = blobs(&f, &sem).iter().map(key).collect();
            let slow: Vec<_> = blobs_per_pixel(&f, &sem).iter().map(key).collect();
            let any_object = sem.iter().any(|&c| matches!(Semantic::decode(c), Semantic::Object { .. }));
            proptest::prop_assert_eq!(slow.is_empty(), !any_object);
            proptest::prop_assert_eq!(fast, slow);
        }
    }

    fn quiet() -> SimulatedDetector {
        SimulatedDetector { cfg: SimDetectorConfig { noise: 0.0, confusion_rate: 0.0, ..Default::default() } }
    }

    #[test]
    fn depth_which_a_live_detector_is_not_sent_cannot_change_a_detection() {
        for depth in [0.6f32, 2.0, 4.9] {
            let near = SimulatedDetector { cfg: SimDetectorConfig::default() }.detect(&frame(ObjectClass::Chair, 3, [5, 5, 20, 25], 1.0));
            let other =
                SimulatedDetector { cfg: SimDetectorConfig::default() }.detect(&frame(ObjectClass::Chair, 3, [5, 5, 20, 25], depth));
            assert_eq!(near.unwrap(), other.unwrap(), "depth {depth}");
        }
    }

    #[test]
    fn confidence_falls_with_apparent_size_below_a_fifth_of_the_image() {
        let conf = |bbox| quiet().detect(&frame(ObjectClass::Chair, 3, bbox, 3.0)).unwrap().first().map_or(0.0, |d| d.confidence);
        // A box 11 pixels across in a 30-row image is above a fifth of it; 4 and 3 below.
        let (big, fifth, small, smaller) = (conf([0, 0, 10, 10]), conf([0, 0, 10, 5]), conf([0, 0, 3, 3]), conf([0, 0, 2, 2]));
        assert!(big >= fifth && fifth > small && small > smaller, "{big} {fifth} {small} {smaller}");
        assert!((size_factor(0.1) - 0.25).abs() < 1e-12 && size_factor(0.5) == 1.0);
    }
}
