//! The YOLO-family COCO detector (`--detector onnx:PATH`) behind the [`Detector`] trait:
//! letterbox to the model's square input, confidence filtering, class-aware NMS, boxes back
//! to frame coordinates, COCO classes mapped onto the six target categories.

use crate::oracle::detector::{Detection, Detector};
use crate::oracle::frame::Frame;
use crate::oracle::onnx::{failure, input_shape, load};
use crate::oracle::OracleError;
use crate::task::Category;
use std::path::Path;
use std::sync::Arc;

/// How a frame was fitted into the model's square input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Letterbox {
    pub size: u32,
    pub scale: f32,
    pub pad_x: f32,
    pub pad_y: f32,
}

impl Letterbox {
    pub fn new(width: u32, height: u32, size: u32) -> Self {
        let scale = (size as f32 / width as f32).min(size as f32 / height as f32);
        let (nw, nh) = ((width as f32 * scale).round(), (height as f32 * scale).round());
        Letterbox { size, scale, pad_x: ((size as f32 - nw) / 2.0).floor(), pad_y: ((size as f32 - nh) / 2.0).floor() }
    }

    /// A box (x0, y0, x1, y1) from input coordinates back to the frame, clipped to it.
    pub fn to_frame(&self, b: [f32; 4], width: u32, height: u32) -> [f32; 4] {
        let x = |v: f32| ((v - self.pad_x) / self.scale).clamp(0.0, width as f32 - 1.0);
        let y = |v: f32| ((v - self.pad_y) / self.scale).clamp(0.0, height as f32 - 1.0);
        [x(b[0]), y(b[1]), x(b[2]), y(b[3])]
    }

    /// The model input: CHW float32 in [0, 1], grey (114) padding, nearest-neighbour
    /// resampling (deterministic, no interpolation library).
    pub fn tensor(&self, f: &Frame) -> Vec<f32> {
        let s = self.size as usize;
        let mut t = vec![114.0 / 255.0; 3 * s * s];
        for y in 0..s {
            for x in 0..s {
                let fx = (x as f32 + 0.5 - self.pad_x) / self.scale;
                let fy = (y as f32 + 0.5 - self.pad_y) / self.scale;
                if fx < 0.0 || fy < 0.0 || fx >= f.width as f32 || fy >= f.height as f32 {
                    continue;
                }
                let i = (fy as usize * f.width as usize + fx as usize) * 3;
                for c in 0..3 {
                    t[c * s * s + y * s + x] = f.rgb[i + c] as f32 / 255.0;
                }
            }
        }
        t
    }
}

/// A decoded candidate in input coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    pub class: usize,
    pub score: f32,
    pub bbox: [f32; 4],
}

/// Decodes YOLO rows (cx, cy, w, h, objectness, class scores…): score = objectness × best
/// class score; rows below `min_score` are dropped.
pub fn decode(rows: &[f32], stride: usize, min_score: f32) -> Vec<Candidate> {
    rows.chunks_exact(stride)
        .filter_map(|r| {
            let (cls, best) = r[5..].iter().enumerate().fold((0, f32::MIN), |acc, (i, &v)| if v > acc.1 { (i, v) } else { acc });
            let score = r[4] * best;
            (score >= min_score).then(|| Candidate {
                class: cls,
                score,
                bbox: [r[0] - r[2] / 2.0, r[1] - r[3] / 2.0, r[0] + r[2] / 2.0, r[1] + r[3] / 2.0],
            })
        })
        .collect()
}

pub fn iou(a: [f32; 4], b: [f32; 4]) -> f32 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = w * h;
    let area = |r: [f32; 4]| (r[2] - r[0]).max(0.0) * (r[3] - r[1]).max(0.0);
    let u = area(a) + area(b) - inter;
    if u <= 0.0 {
        0.0
    } else {
        inter / u
    }
}

/// Class-aware non-maximum suppression: highest score first (ties → earlier row); a box is
/// dropped when it overlaps a kept box of the same class by more than `max_iou`.
pub fn nms(mut c: Vec<Candidate>, max_iou: f32) -> Vec<Candidate> {
    let mut order: Vec<usize> = (0..c.len()).collect();
    order.sort_by(|&a, &b| c[b].score.total_cmp(&c[a].score).then(a.cmp(&b)));
    let mut kept: Vec<Candidate> = Vec::new();
    for i in order {
        if kept.iter().all(|k| k.class != c[i].class || iou(k.bbox, c[i].bbox) <= max_iou) {
            kept.push(c[i]);
        }
    }
    c.clear();
    kept
}

/// COCO (80-class, 0-based) → the HM3D ObjectNav categories.
pub fn coco_category(class: usize) -> Option<Category> {
    match class {
        56 => Some(Category::Chair),
        57 => Some(Category::Sofa),
        58 => Some(Category::Plant),
        59 => Some(Category::Bed),
        61 => Some(Category::Toilet),
        62 => Some(Category::TvMonitor),
        _ => None,
    }
}

pub struct OnnxDetector {
    session: ort::session::Session,
    id: String,
    size: u32,
    pub min_score: f32,
    pub max_iou: f32,
}

impl OnnxDetector {
    /// Loads a YOLO export with input `images` [1, 3, S, S] and output `output` [1, N, 85].
    pub fn load(path: &Path) -> Result<Self, OracleError> {
        let m = load("detector", path)?;
        let shape = input_shape(&m, "images", "detector", path)?;
        let size = match shape[..] {
            [_, 3, h, w] if h > 0 && h == w => h as u32,
            _ => return Err(failure("detector", path, format!("input `images` is {shape:?}, not [1, 3, S, S]"))),
        };
        Ok(OnnxDetector { session: m.session, id: format!("onnx-detector/{}", m.sha16), size, min_score: 0.25, max_iou: 0.45 })
    }
}

impl Detector for OnnxDetector {
    fn id(&self) -> &str {
        &self.id
    }

    fn detect(&mut self, frame: &Arc<Frame>) -> Result<Vec<Detection>, OracleError> {
        let fail = |m: String| OracleError::Failed { oracle: self.id.clone(), message: m };
        let lb = Letterbox::new(frame.width, frame.height, self.size);
        let s = self.size as usize;
        let input = ort::value::Tensor::from_array(([1usize, 3, s, s], lb.tensor(frame))).map_err(|e| fail(e.to_string()))?;
        let outputs = self.session.run(ort::inputs!["images" => input]).map_err(|e| fail(e.to_string()))?;
        let (shape, rows) = outputs["output"].try_extract_tensor::<f32>().map_err(|e| fail(e.to_string()))?;
        let stride = *shape.last().unwrap_or(&0) as usize;
        if stride < 6 {
            return Err(fail(format!("unexpected output shape {shape:?}")));
        }
        let kept = nms(decode(rows, stride, self.min_score), self.max_iou);
        Ok(kept
            .into_iter()
            .filter_map(|c| {
                coco_category(c.class).map(|category| Detection {
                    category,
                    confidence: c.score,
                    bbox: lb.to_frame(c.bbox, frame.width, frame.height),
                })
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn letterbox_maths() {
        // 128×64 into 64: scale 0.5, 64×32 image, 16 px of padding above and below.
        let lb = Letterbox::new(128, 64, 64);
        assert_eq!((lb.scale, lb.pad_x, lb.pad_y), (0.5, 0.0, 16.0));
        assert_eq!(lb.to_frame([22.0, 27.0, 42.0, 37.0], 128, 64), [44.0, 22.0, 84.0, 42.0]);
        // Portrait: padding left and right.
        let lb = Letterbox::new(50, 100, 64);
        assert_eq!((lb.scale, lb.pad_x, lb.pad_y), (0.64, 16.0, 0.0));
        // Padding is grey, the image is copied.
        let mut f = Frame::blank(128, 64);
        f.rgb.iter_mut().for_each(|p| *p = 255);
        let t = Letterbox::new(128, 64, 64).tensor(&f);
        assert_eq!(t[0], 114.0 / 255.0);
        assert_eq!(t[20 * 64 + 10], 1.0);
    }

    #[test]
    fn decode_and_class_aware_nms() {
        let mut rows = vec![0.0f32; 4 * 85];
        let mut set = |i: usize, v: [f32; 5], cls: usize| {
            rows[i * 85..i * 85 + 5].copy_from_slice(&v);
            rows[i * 85 + 5 + cls] = 1.0;
        };
        set(0, [32.0, 32.0, 20.0, 10.0, 0.9], 57);
        set(1, [33.0, 32.0, 20.0, 10.0, 0.8], 57);
        set(2, [33.0, 32.0, 20.0, 10.0, 0.7], 56);
        set(3, [50.0, 50.0, 6.0, 6.0, 0.1], 56);
        let c = decode(&rows, 85, 0.25);
        assert_eq!(c.len(), 3);
        assert_eq!(c[0].bbox, [22.0, 27.0, 42.0, 37.0]);
        let k = nms(c, 0.45);
        // The overlapping couch goes; the chair on the same spot stays (another class).
        assert_eq!(k.iter().map(|c| (c.class, c.score)).collect::<Vec<_>>(), vec![(57, 0.9), (56, 0.7)]);
        assert!((iou([0.0, 0.0, 2.0, 2.0], [1.0, 0.0, 3.0, 2.0]) - 1.0 / 3.0).abs() < 1e-6);
        assert_eq!(coco_category(57), Some(Category::Sofa));
        assert_eq!(coco_category(0), None);
    }
}
