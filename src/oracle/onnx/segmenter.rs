//! Mobile-SAM (`--segmenter onnx:ENCODER,DECODER`) behind the [`Segmenter`] trait: the
//! image encoder runs on the frame, the prompt decoder on the encoder's embedding with the
//! detection's box as the prompt, and the chosen mask comes back at frame size.
//!
//! The signatures are those of SAM's own ONNX export, which Mobile-SAM shares:
//! - encoder: input `image` float32 [1, 3, S, S] (S = 1024 for Mobile-SAM): the frame
//!   resized so its longer side is S (bilinear, half-pixel centres), normalised with SAM's
//!   pixel mean and standard deviation, zero-padded on the right and at the bottom; its
//!   first output is the embedding.
//! - decoder: inputs `image_embeddings`, `point_coords` [1, P, 2], `point_labels` [1, P],
//!   `mask_input` [1, 1, M, M], `has_mask_input` \[1\], `orig_im_size` \[2\]; outputs `masks`
//!   [1, K, H, W] (logits) and `iou_predictions` [1, K]. A box prompt is its two corners
//!   with the labels 2 (top left) and 3 (bottom right), in the resized frame's pixels.
//!
//! Post-processing: the mask with the highest predicted IoU, thresholded at logit 0. A
//! decoder exported with `orig_im_size` upscaling returns masks at frame size, used as they
//! are; one that returns low-resolution masks over the padded S×S input is sampled back at
//! each frame pixel's centre (nearest), so both kinds of export work.

use crate::oracle::frame::Frame;
use crate::oracle::onnx::{failure, input_shape, load};
use crate::oracle::segmenter::{Mask, Segmenter};
use crate::oracle::OracleError;
use std::path::Path;
use std::sync::Arc;

/// SAM's pixel normalisation (RGB, 0–255 scale).
pub const PIXEL_MEAN: [f32; 3] = [123.675, 116.28, 103.53];
pub const PIXEL_STD: [f32; 3] = [58.395, 57.12, 57.375];

/// How a frame is fitted into the encoder's S×S input: longer side scaled to S, the rest
/// padded (SAM's `ResizeLongestSide`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SamResize {
    pub size: u32,
    pub width: u32,
    pub height: u32,
    pub new_width: u32,
    pub new_height: u32,
}

impl SamResize {
    pub fn new(width: u32, height: u32, size: u32) -> Self {
        let scale = size as f64 / width.max(height) as f64;
        let r = |v: u32| ((v as f64 * scale + 0.5) as u32).clamp(1, size);
        SamResize { size, width, height, new_width: r(width), new_height: r(height) }
    }

    /// A frame point in the resized frame's pixel coordinates (SAM's `apply_coords`).
    pub fn point(&self, x: f32, y: f32) -> [f32; 2] {
        [x * self.new_width as f32 / self.width as f32, y * self.new_height as f32 / self.height as f32]
    }

    /// The encoder input: CHW float32, bilinear resize with half-pixel centres, SAM
    /// normalisation, zero padding (zero after normalisation, as SAM pads).
    pub fn tensor(&self, f: &Frame) -> Vec<f32> {
        let s = self.size as usize;
        let (w, h) = (f.width as usize, f.height as usize);
        let mut t = vec![0.0f32; 3 * s * s];
        let sx = w as f32 / self.new_width as f32;
        let sy = h as f32 / self.new_height as f32;
        // Source taps per output column, computed once.
        let taps = |o: usize, scale: f32, n: usize| {
            let p = ((o as f32 + 0.5) * scale - 0.5).clamp(0.0, (n - 1) as f32);
            let i0 = p as usize;
            (i0, (i0 + 1).min(n - 1), p - i0 as f32)
        };
        let cols: Vec<(usize, usize, f32)> = (0..self.new_width as usize).map(|x| taps(x, sx, w)).collect();
        for y in 0..self.new_height as usize {
            let (y0, y1, fy) = taps(y, sy, h);
            for (x, &(x0, x1, fx)) in cols.iter().enumerate() {
                for c in 0..3 {
                    let p = |yy: usize, xx: usize| f.rgb[(yy * w + xx) * 3 + c] as f32;
                    let top = p(y0, x0) + (p(y0, x1) - p(y0, x0)) * fx;
                    let bottom = p(y1, x0) + (p(y1, x1) - p(y1, x0)) * fx;
                    let v = top + (bottom - top) * fy;
                    t[c * s * s + y * s + x] = (v - PIXEL_MEAN[c]) / PIXEL_STD[c];
                }
            }
        }
        t
    }

    /// The box prompt: corners in resized pixels, labels 2 and 3.
    pub fn box_prompt(&self, bbox: [f32; 4]) -> ([f32; 4], [f32; 2]) {
        let a = self.point(bbox[0], bbox[1]);
        let b = self.point(bbox[2], bbox[3]);
        ([a[0], a[1], b[0], b[1]], [2.0, 3.0])
    }
}

/// The index of the mask with the highest predicted IoU (ties → the first).
pub fn select_mask(iou: &[f32]) -> usize {
    iou.iter().enumerate().fold((0, f32::NEG_INFINITY), |acc, (i, &v)| if v > acc.1 { (i, v) } else { acc }).0
}

/// One mask's logits (`mh` × `mw`, row-major) back to the frame as a binary mask: as they
/// are when already at frame size, else sampled from the padded S×S square at each frame
/// pixel's centre.
pub fn mask_to_frame(logits: &[f32], mh: usize, mw: usize, r: &SamResize) -> Mask {
    let (w, h) = (r.width as usize, r.height as usize);
    let mut bits = vec![0u8; w * h];
    if (mh, mw) == (h, w) {
        for (b, &l) in bits.iter_mut().zip(logits) {
            *b = (l > 0.0) as u8;
        }
    } else {
        let kx = r.new_width as f64 / w as f64 * mw as f64 / r.size as f64;
        let ky = r.new_height as f64 / h as f64 * mh as f64 / r.size as f64;
        let cols: Vec<usize> = (0..w).map(|u| (((u as f64 + 0.5) * kx) as usize).min(mw - 1)).collect();
        for v in 0..h {
            let row = (((v as f64 + 0.5) * ky) as usize).min(mh - 1) * mw;
            for (u, &c) in cols.iter().enumerate() {
                bits[v * w + u] = (logits[row + c] > 0.0) as u8;
            }
        }
    }
    Mask { width: r.width, height: r.height, bits }
}

pub struct OnnxSegmenter {
    encoder: ort::session::Session,
    decoder: ort::session::Session,
    id: String,
    size: u32,
    mask_input: usize,
}

impl OnnxSegmenter {
    /// Loads a Mobile-SAM encoder and decoder (see the module doc for the signatures).
    pub fn load(encoder: &Path, decoder: &Path) -> Result<Self, OracleError> {
        let enc = load("segmenter encoder", encoder)?;
        let shape = input_shape(&enc, "image", "segmenter encoder", encoder)?;
        let size = match shape[..] {
            [_, 3, h, w] if h > 0 && h == w => h as u32,
            _ => return Err(failure("segmenter encoder", encoder, format!("input `image` is {shape:?}, not [1, 3, S, S]"))),
        };
        let dec = load("segmenter decoder", decoder)?;
        for name in ["image_embeddings", "point_coords", "point_labels", "has_mask_input", "orig_im_size"] {
            input_shape(&dec, name, "segmenter decoder", decoder)?;
        }
        let mask_input = match input_shape(&dec, "mask_input", "segmenter decoder", decoder)?[..] {
            [_, _, m, _] if m > 0 => m as usize,
            _ => size as usize / 4,
        };
        for name in ["masks", "iou_predictions"] {
            if !dec.session.outputs().iter().any(|o| o.name() == name) {
                return Err(failure("segmenter decoder", decoder, format!("the model has no output `{name}`")));
            }
        }
        Ok(OnnxSegmenter {
            id: format!("onnx-mobile-sam/{}+{}", enc.sha16, dec.sha16),
            encoder: enc.session,
            decoder: dec.session,
            size,
            mask_input,
        })
    }

    fn fail(&self, m: impl std::fmt::Display) -> OracleError {
        OracleError::Failed { oracle: self.id.clone(), message: m.to_string() }
    }

    /// The encoder's embedding of a frame: its shape and values.
    pub fn encode(&mut self, frame: &Frame) -> Result<(Vec<i64>, Vec<f32>), OracleError> {
        let r = SamResize::new(frame.width, frame.height, self.size);
        let s = self.size as usize;
        let input = ort::value::Tensor::from_array(([1usize, 3, s, s], r.tensor(frame))).map_err(|e| self.fail(e))?;
        let out = self
            .encoder
            .run(ort::inputs!["image" => input])
            .map_err(|e| OracleError::Failed { oracle: self.id.clone(), message: e.to_string() })?;
        let (shape, data) =
            out[0].try_extract_tensor::<f32>().map_err(|e| OracleError::Failed { oracle: self.id.clone(), message: e.to_string() })?;
        Ok((shape.iter().copied().collect(), data.to_vec()))
    }
}

impl Segmenter for OnnxSegmenter {
    fn id(&self) -> &str {
        &self.id
    }

    fn segment(&mut self, frame: &Arc<Frame>, bbox: [f32; 4]) -> Result<Mask, OracleError> {
        let r = SamResize::new(frame.width, frame.height, self.size);
        let (eshape, emb) = self.encode(frame)?;
        let (coords, labels) = r.box_prompt(bbox);
        let m = self.mask_input;
        let t = |e: ort::Error| self.fail(e);
        let inputs = ort::inputs![
            "image_embeddings" => ort::value::Tensor::from_array((eshape, emb)).map_err(t)?,
            "point_coords" => ort::value::Tensor::from_array(([1usize, 2, 2], coords.to_vec())).map_err(t)?,
            "point_labels" => ort::value::Tensor::from_array(([1usize, 2], labels.to_vec())).map_err(t)?,
            "mask_input" => ort::value::Tensor::from_array(([1usize, 1, m, m], vec![0.0f32; m * m])).map_err(t)?,
            "has_mask_input" => ort::value::Tensor::from_array(([1usize], vec![0.0f32])).map_err(t)?,
            "orig_im_size" => ort::value::Tensor::from_array(([2usize], vec![frame.height as f32, frame.width as f32])).map_err(t)?,
        ];
        let id = self.id.clone();
        let fail = |m: String| OracleError::Failed { oracle: id.clone(), message: m };
        let out = self.decoder.run(inputs).map_err(|e| fail(e.to_string()))?;
        let (ishape, iou) = out["iou_predictions"].try_extract_tensor::<f32>().map_err(|e| fail(e.to_string()))?;
        let (mshape, masks) = out["masks"].try_extract_tensor::<f32>().map_err(|e| fail(e.to_string()))?;
        let (k, mh, mw) = match mshape[..] {
            [1, k, mh, mw] if k > 0 && mh > 0 && mw > 0 => (k as usize, mh as usize, mw as usize),
            _ => return Err(fail(format!("output `masks` is {mshape:?}, not [1, K, H, W]"))),
        };
        if iou.len() != k {
            return Err(fail(format!("output `iou_predictions` is {ishape:?} for {k} masks")));
        }
        let best = select_mask(iou);
        Ok(mask_to_frame(&masks[best * mh * mw..(best + 1) * mh * mw], mh, mw, &r))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resize_longest_side_and_coordinates() {
        let r = SamResize::new(640, 480, 1024);
        assert_eq!((r.new_width, r.new_height), (1024, 768));
        assert_eq!(r.point(320.0, 240.0), [512.0, 384.0]);
        let (c, l) = r.box_prompt([10.0, 20.0, 100.0, 200.0]);
        assert_eq!(c, [16.0, 32.0, 160.0, 320.0]);
        assert_eq!(l, [2.0, 3.0]);
        // Odd sizes round as SAM does (int(v * scale + 0.5)).
        let r = SamResize::new(333, 100, 64);
        assert_eq!((r.new_width, r.new_height), (64, 19));
    }

    #[test]
    fn encoder_input_is_normalised_and_padded() {
        // 4×2 frame, left half black, right half white, into 8: 8×4 image, 4 rows of pad.
        let mut f = Frame::blank(4, 2);
        for v in 0..2 {
            for u in 2..4 {
                f.rgb[(v * 4 + u) * 3..(v * 4 + u) * 3 + 3].copy_from_slice(&[255, 255, 255]);
            }
        }
        let r = SamResize::new(4, 2, 8);
        let t = r.tensor(&f);
        let norm = |v: f32, c: usize| (v - PIXEL_MEAN[c]) / PIXEL_STD[c];
        assert_eq!(t[0], norm(0.0, 0));
        assert_eq!(t[7], norm(255.0, 0));
        // Output column 3 samples source x = 1.25: a quarter of the way from pixel 1
        // (black) to pixel 2 (white).
        assert!((t[3] - norm(63.75, 0)).abs() < 1e-5, "{}", t[3]);
        assert_eq!(t[2 * 64 + 5 * 8], 0.0, "padding rows are zero");
        assert_eq!(t[64 + 7], norm(255.0, 1));
    }

    #[test]
    fn masks_back_to_the_frame() {
        let r = SamResize::new(8, 4, 8);
        // Full-size logits are thresholded as they are.
        let full: Vec<f32> = (0..32).map(|i| if i % 8 < 2 { 1.0 } else { -1.0 }).collect();
        let m = mask_to_frame(&full, 4, 8, &r);
        assert_eq!(m.count(), 8);
        assert_eq!(&m.bits[..8], &[1, 1, 0, 0, 0, 0, 0, 0]);
        // Low resolution (2×2 over the padded 8×8): only the top-left cell is on. It covers
        // the padded square's x, y ∈ [0, 4), which is frame x ∈ [0, 4), all 4 frame rows.
        let low = [1.0, -1.0, -1.0, -1.0];
        let m = mask_to_frame(&low, 2, 2, &r);
        assert_eq!(m.count(), 16);
        assert_eq!(&m.bits[..8], &[1, 1, 1, 1, 0, 0, 0, 0]);
        assert_eq!(select_mask(&[0.2, 0.9, 0.9]), 1);
    }
}
