//! Animated GIFs of an episode: each frame the RGB image the agent saw (with the
//! detection box it pursued) beside the top-down map of that moment (value map,
//! frontiers, the chosen frontier, the waypoint, the path so far), a legend and a line
//! saying the step, action and phase; the last frame says the outcome and its cause.
//!
//! Frames go to the file as they are drawn (memory stays one frame's), in one fixed
//! 256-colour palette (a 6×6×6 colour cube and 40 greys): no per-frame quantisation, so
//! encoding costs a table lookup per pixel.

use crate::core::agent::{Agent, StepRecord};
use crate::oracle::frame::Frame;
use crate::viz::episode::{legend, value_scale, MapLayer, CHOSEN, FRONTIER, OBSTACLE, PATH, START, WAYPOINT};
use crate::viz::Canvas;
use crate::viz::VizError;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

/// The fixed palette: 216 cube colours, then 40 greys.
fn palette() -> Vec<u8> {
    let mut p = Vec::with_capacity(768);
    for r in 0..6u32 {
        for g in 0..6u32 {
            for b in 0..6u32 {
                p.extend([r * 51, g * 51, b * 51].map(|v| v as u8));
            }
        }
    }
    for k in 0..40u32 {
        let v = (k * 255 / 39) as u8;
        p.extend([v, v, v]);
    }
    p
}

/// The palette index of a colour: a grey for near-greys, else the nearest cube colour.
fn index(c: &[u8]) -> u8 {
    let (r, g, b) = (c[0] as i32, c[1] as i32, c[2] as i32);
    if (r - g).abs() < 10 && (g - b).abs() < 10 && (r - b).abs() < 10 {
        let v = (r + g + b) / 3;
        return 216 + ((v * 39 + 127) / 255) as u8;
    }
    let q = |v: i32| ((v * 5 + 127) / 255) as u8;
    36 * q(r) + 6 * q(g) + q(b)
}

/// An animation being written.
pub struct Gif {
    enc: gif::Encoder<BufWriter<File>>,
    path: std::path::PathBuf,
    w: usize,
    h: usize,
    pub frames: usize,
}

impl Gif {
    /// Starts `path` (frames `w`×`h`, at most 65535 each way), shown `delay_cs`
    /// hundredths of a second per frame, looping.
    pub fn create(path: &Path, w: usize, h: usize) -> Result<Gif, VizError> {
        let too_large = |side, pixels| VizError::TooLarge { path: path.to_path_buf(), side, pixels };
        let (gw, gh) = (u16::try_from(w).map_err(|_| too_large("wide", w))?, u16::try_from(h).map_err(|_| too_large("tall", h))?);
        let f = File::create(path).map_err(|source| VizError::File { path: path.to_path_buf(), source })?;
        let encoding = |e: gif::EncodingError| VizError::Encode { path: path.to_path_buf(), reason: e.to_string() };
        let mut enc = gif::Encoder::new(BufWriter::new(f), gw, gh, &palette()).map_err(encoding)?;
        enc.set_repeat(gif::Repeat::Infinite).map_err(encoding)?;
        Ok(Gif { enc, path: path.to_path_buf(), w, h, frames: 0 })
    }
    /// Adds a frame (a canvas of the animation's size), shown `delay_cs` hundredths of a
    /// second.
    pub fn push(&mut self, c: &Canvas, delay_cs: u16) -> Result<(), VizError> {
        if (c.w, c.h) != (self.w, self.h) {
            return Err(VizError::FrameSize {
                path: self.path.clone(),
                width: c.w,
                height: c.h,
                animation_width: self.w,
                animation_height: self.h,
            });
        }
        let px: Vec<u8> = c.px.chunks_exact(3).map(index).collect();
        let mut f = gif::Frame::from_indexed_pixels(self.w as u16, self.h as u16, px, None);
        f.delay = delay_cs;
        self.enc.write_frame(&f).map_err(|e| VizError::Encode { path: self.path.clone(), reason: e.to_string() })?;
        self.frames += 1;
        Ok(())
    }
}

/// Lays out the frames of one episode's animation: the map's base (the house, dimmed,
/// with its legend) drawn once, the camera panel's size.
pub struct Layout {
    base: Canvas,
    layer: MapLayer,
    /// Where the map's canvas sits in the frame, and the camera panel's size.
    map_x: usize,
    cam_w: usize,
    cam_h: usize,
    /// The camera image's integer zoom (up) or stride (down).
    up: usize,
    down: usize,
    pub w: usize,
    pub h: usize,
}

const STRIP_H: usize = 64;
const PANEL_H: usize = 240;

impl Layout {
    /// `base` is the map canvas with its legend column (see [`crate::viz::episode::base`]);
    /// the camera images are `cam_w`×`cam_h`.
    pub fn new(mut base: Canvas, layer: MapLayer, map_w: usize, house: bool, cam_w: u32, cam_h: u32) -> Layout {
        let (cw, ch) = (cam_w.max(1) as usize, cam_h.max(1) as usize);
        let (up, down) = if ch <= PANEL_H { ((PANEL_H / ch).max(1), 1) } else { (1, ch.div_ceil(PANEL_H)) };
        let (pw, ph) = (cw * up / down, ch * up / down);
        // The legend of the marks, under the house's own, in the legend column.
        let keys = [
            (Some(PATH), "path so far (odometry)".to_string()),
            (Some(OBSTACLE), "obstacles (agent's map)".to_string()),
            (Some(FRONTIER), "frontiers".to_string()),
            (Some(CHOSEN), "chosen frontier".to_string()),
            (Some(WAYPOINT), "waypoint".to_string()),
            (Some(START), "start".to_string()),
            (Some([0, 0, 0]), "agent (line: heading)".to_string()),
            (Some([255, 230, 0]), "camera: detection pursued".to_string()),
        ];
        let mut col = Canvas::new(base.w - map_w, 4000, [250, 250, 250]);
        let y = legend(&mut col, 10, 12, &keys) + 6;
        let y = value_scale(&mut col, 10, y) + 6;
        let y = if house { crate::viz::house_legend(&mut col, 10, y) } else { y };
        base.paste_column(&col, map_w, y as usize + 8, [250, 250, 250]);
        let w = pw + 10 + base.w;
        let h = ph.max(base.h) + STRIP_H;
        Layout { map_x: pw + 10, cam_w: pw, cam_h: ph, up, down, w, h, base, layer }
    }

    /// One frame: the camera image with the pursued box, the map now, and `caption`.
    pub fn frame(&self, rgb: &Frame, rec: &StepRecord, agent: &Agent, path: &[(f64, f64)], caption: &[String]) -> Canvas {
        let mut c = Canvas::new(self.w, self.h, [255, 255, 255]);
        // Camera panel.
        let fw = rgb.width as usize;
        for y in 0..self.cam_h {
            for x in 0..self.cam_w {
                let (sx, sy) = (x * self.down / self.up, y * self.down / self.up);
                let i = (sy * fw + sx) * 3;
                if let Some(p) = rgb.rgb.get(i..i + 3) {
                    c.put(x as i64, y as i64, [p[0], p[1], p[2]]);
                }
            }
        }
        if let Some(d) = &rec.detection {
            let s = |v: f32| (v as f64 * self.up as f64 / self.down as f64) as i64;
            c.outline(s(d.bbox[0]), s(d.bbox[1]), s(d.bbox[2]), s(d.bbox[3]), [255, 230, 0], 2);
            let label = format!("{} {:.2}", d.category, d.confidence);
            let ty = (s(d.bbox[1]) - 10).max(0);
            let tx = s(d.bbox[0]).clamp(0, (self.cam_w as i64 - Canvas::text_width(&label, 1)).max(0));
            c.rect(tx, ty, tx + Canvas::text_width(&label, 1), ty + 8, [0, 0, 0]);
            c.text(tx, ty, &label, [255, 230, 0], 1);
        }
        c.text(4, self.cam_h as i64 + 4, "camera (RGB the agent saw)", [60, 60, 60], 1);
        // Map panel.
        let mut m = Canvas { w: self.base.w, h: self.base.h, px: self.base.px.clone(), clipped_text: false };
        self.layer.draw(&mut m, agent, Some(rec));
        for w in path.windows(2) {
            let (a, b) = (self.layer.view.px(w[0].0, w[0].1), self.layer.view.px(w[1].0, w[1].1));
            m.line(a.0, a.1, b.0, b.1, PATH, 2);
        }
        if let Some(&(x, y)) = path.first() {
            let (sx, sy) = self.layer.view.px(x, y);
            m.disc(sx, sy, 5, START);
        }
        for y in 0..m.h {
            let (src, dst) = (y * m.w * 3, (y * self.w + self.map_x) * 3);
            c.px[dst..dst + m.w * 3].copy_from_slice(&m.px[src..src + m.w * 3]);
        }
        c.clipped_text |= m.clipped_text;
        let mut y = (self.h - STRIP_H + 6) as i64;
        for line in caption.iter().take(4) {
            c.text(6, y, line, [0, 0, 0], 1);
            y += 14;
        }
        c
    }
}
