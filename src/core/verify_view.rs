//! The verification view (paper §II-D): what the VLM is shown when it is asked whether a
//! detection really is the target.
//!
//! The paper sends the camera view. A whole frame with no marker makes the question
//! ill-posed — in a view holding a chair and a couch, "is the detected object a couch?"
//! has no object to refer to — so the request shows which object to judge:
//!
//! - `boxed` (default): the full frame with the detection's box drawn on it in pure red,
//!   just outside the box so that no pixel of the object is covered. One image, as
//!   LLaVA-1.6 was trained on one image per prompt (Ollama handles several unreliably;
//!   vLLM needs `--limit-mm-per-prompt` for more).
//! - `crop`: the box plus a margin, cut from the boxed frame (so the red box shows in it
//!   too and one prompt serves every mode).
//! - `both`: the boxed frame, then the crop.
//!
//! The semantic stand-in of every image goes through the same drawing and cutting, the
//! box's pixels becoming [`SEMANTIC_MARK`]: a simulated verifier sees the box exactly where
//! the live model sees it, and judges only what is inside it.

use crate::oracle::frame::{Frame, SEMANTIC_MARK};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Which image(s) a verification request carries (`--verify-image`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VerifyImage {
    #[default]
    Boxed,
    Crop,
    Both,
}

impl VerifyImage {
    pub fn is_boxed(&self) -> bool {
        *self == VerifyImage::Boxed
    }
    pub fn as_str(self) -> &'static str {
        match self {
            VerifyImage::Boxed => "boxed",
            VerifyImage::Crop => "crop",
            VerifyImage::Both => "both",
        }
    }
}

/// The colour of the drawn box.
pub const BOX_RGB: [u8; 3] = [255, 0, 0];

/// The box's line width in pixels: 1 at 160×120, 4 at 640×480.
pub fn line_width(width: u32, height: u32) -> u32 {
    (width.min(height) / 120).max(1)
}

/// The margin around the box in a crop: 15 % of the box's larger side, at least 8 pixels.
fn margin(b: [f32; 4]) -> u32 {
    let side = f32::max(b[2] - b[0], b[3] - b[1]).max(0.0);
    ((0.15 * side) as u32).max(8)
}

/// The detection's box in whole pixels inside the image, x0 y0 x1 y1 inclusive; None
/// when it lies outside.
fn pixel_box(w: u32, h: u32, b: [f32; 4]) -> Option<[u32; 4]> {
    if w == 0 || h == 0 || !b.iter().all(|v| v.is_finite()) {
        return None;
    }
    let clamp = |v: f32, hi: u32| (v.max(0.0) as u32).min(hi - 1);
    let (x0, y0, x1, y1) = (clamp(b[0], w), clamp(b[1], h), clamp(b[2], w), clamp(b[3], h));
    (x0 <= x1 && y0 <= y1 && b[2] >= 0.0 && b[3] >= 0.0 && b[0] < w as f32 && b[1] < h as f32).then_some([x0, y0, x1, y1])
}

/// The frame with the box drawn around `bbox` (RGB and semantic stand-in; no depth: a VLM
/// is not sent depth).
pub fn boxed(frame: &Frame, bbox: [f32; 4]) -> Frame {
    let (w, h) = (frame.width, frame.height);
    let mut rgb = frame.rgb.clone();
    let mut sem = frame.semantic.clone();
    if let Some([x0, y0, x1, y1]) = pixel_box(w, h, bbox) {
        let t = line_width(w, h) as i64;
        // The ring of width t just outside the box (clipped to the image).
        let (ox0, oy0, ox1, oy1) = (x0 as i64 - t, y0 as i64 - t, x1 as i64 + t, y1 as i64 + t);
        for v in oy0.max(0)..=oy1.min(h as i64 - 1) {
            for u in ox0.max(0)..=ox1.min(w as i64 - 1) {
                let inside = u >= x0 as i64 && u <= x1 as i64 && v >= y0 as i64 && v <= y1 as i64;
                if inside {
                    continue;
                }
                let i = v as usize * w as usize + u as usize;
                rgb[3 * i..3 * i + 3].copy_from_slice(&BOX_RGB);
                if let Some(s) = sem.as_mut() {
                    s[i] = SEMANTIC_MARK;
                }
            }
        }
    }
    Frame::new(w, h, rgb, Vec::new(), sem)
}

/// The region of `image` around `bbox` with the margin (clipped to the image).
pub fn crop(image: &Frame, bbox: [f32; 4]) -> Frame {
    let (w, h) = (image.width, image.height);
    let Some([x0, y0, x1, y1]) = pixel_box(w, h, bbox) else {
        return Frame::new(w, h, image.rgb.clone(), Vec::new(), image.semantic.clone());
    };
    let m = margin(bbox);
    let (cx0, cy0) = (x0.saturating_sub(m), y0.saturating_sub(m));
    let (cx1, cy1) = ((x1 + m).min(w - 1), (y1 + m).min(h - 1));
    let (cw, ch) = (cx1 - cx0 + 1, cy1 - cy0 + 1);
    let mut rgb = Vec::with_capacity(cw as usize * ch as usize * 3);
    let mut sem = image.semantic.as_ref().map(|_| Vec::with_capacity(cw as usize * ch as usize));
    for v in cy0..=cy1 {
        let row = v as usize * w as usize;
        rgb.extend_from_slice(&image.rgb[3 * (row + cx0 as usize)..3 * (row + cx1 as usize + 1)]);
        if let (Some(out), Some(s)) = (sem.as_mut(), image.semantic.as_ref()) {
            out.extend_from_slice(&s[row + cx0 as usize..row + cx1 as usize + 1]);
        }
    }
    Frame::new(cw, ch, rgb, Vec::new(), sem)
}

/// The images of a verification request for a detection in `frame`, in order.
pub fn images(frame: &Frame, bbox: [f32; 4], mode: VerifyImage) -> Vec<Arc<Frame>> {
    let whole = boxed(frame, bbox);
    match mode {
        VerifyImage::Boxed => vec![Arc::new(whole)],
        VerifyImage::Crop => vec![Arc::new(crop(&whole, bbox))],
        VerifyImage::Both => {
            let c = crop(&whole, bbox);
            vec![Arc::new(whole), Arc::new(c)]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(w: u32, h: u32) -> Frame {
        let n = (w * h) as usize;
        Frame::new(w, h, vec![10; n * 3], vec![1.0; n], Some((0..n as u32).collect()))
    }

    #[test]
    fn the_box_is_drawn_just_outside_the_detection_and_marked_in_the_stand_in() {
        let f = frame(40, 30);
        let b = boxed(&f, [10.0, 5.0, 19.0, 14.0]);
        let sem = b.semantic.as_ref().unwrap();
        let at = |u: usize, v: usize| (&b.rgb[3 * (v * 40 + u)..3 * (v * 40 + u) + 3], sem[v * 40 + u]);
        // The ring (width 1 at this size) is red and marked; the box's own pixels are not.
        assert_eq!(at(9, 4), (&BOX_RGB[..], SEMANTIC_MARK));
        assert_eq!(at(20, 15), (&BOX_RGB[..], SEMANTIC_MARK));
        assert_eq!(at(15, 4), (&BOX_RGB[..], SEMANTIC_MARK));
        assert_eq!(at(10, 5), (&[10u8, 10, 10][..], (5 * 40 + 10) as u32));
        assert_eq!(at(19, 14), (&[10u8, 10, 10][..], (14 * 40 + 19) as u32));
        assert_eq!(at(21, 10), (&[10u8, 10, 10][..], (10 * 40 + 21) as u32));
        assert!(b.depth.is_empty(), "a VLM is sent no depth");
        let marks = sem.iter().filter(|&&s| s == SEMANTIC_MARK).count();
        assert_eq!(marks, 12 * 12 - 10 * 10);
        // Clipped at the border, and a box outside the image draws nothing.
        let edge = boxed(&f, [0.0, 0.0, 39.0, 29.0]);
        assert!(!edge.semantic.unwrap().contains(&SEMANTIC_MARK));
        assert_eq!(boxed(&f, [50.0, 40.0, 60.0, 50.0]).rgb, f.rgb);
        assert_eq!(boxed(&f, [f32::NAN, 0.0, 3.0, 3.0]).rgb, f.rgb);
    }

    #[test]
    fn the_crop_is_the_box_and_its_margin_cut_the_same_way_from_both_images() {
        let f = frame(100, 80);
        let bbox = [30.0, 20.0, 49.0, 39.0];
        let imgs = images(&f, bbox, VerifyImage::Both);
        assert_eq!(imgs.len(), 2);
        let c = &imgs[1];
        // 20 px box, margin 8: 36 × 36 from (22, 12).
        assert_eq!((c.width, c.height), (36, 36));
        let whole = &imgs[0];
        for v in 0..36usize {
            for u in 0..36usize {
                let (gu, gv) = (u + 22, v + 12);
                assert_eq!(c.rgb[3 * (v * 36 + u)..3 * (v * 36 + u) + 3], whole.rgb[3 * (gv * 100 + gu)..3 * (gv * 100 + gu) + 3]);
                assert_eq!(c.semantic.as_ref().unwrap()[v * 36 + u], whole.semantic.as_ref().unwrap()[gv * 100 + gu]);
            }
        }
        assert!(c.semantic.as_ref().unwrap().contains(&SEMANTIC_MARK), "the box shows in the crop too");
        // Near the border the crop is clipped.
        let c = crop(&f, [0.0, 0.0, 5.0, 5.0]);
        assert_eq!((c.width, c.height), (14, 14));
        assert_eq!(images(&f, bbox, VerifyImage::Boxed).len(), 1);
        assert_eq!(images(&f, bbox, VerifyImage::Crop)[0].width, 36);
    }
}
