//! Seeing what happened, for people: top-down pictures of a house (`render-scene`) and of
//! an episode (`run --render DIR`, or replayed from a trace: [`replayed`]), GIF animations
//! ([`animate`]), charts as SVG and PNG ([`chart`], [`plot`]: `eval plot`), the HTML
//! report ([`report`]: `histnav report`) and the Foxglove export ([`foxglove`]:
//! `export foxglove`). Nothing here feeds a decision or a hash.
//!
//! Raster drawing is a few primitives on an RGB canvas (cells and boxes map to pixel
//! rectangles, paths to lines), text from the `font8x8` bitmap font, PNG encoding by the
//! `png` crate.

use crate::sim::category::{ObjectClass, RoomType};
use crate::sim::house::{House, Material};
use std::path::Path;

pub mod animate;
pub mod chart;
pub mod episode;
mod error;
pub mod foxglove;
pub mod plot;
pub mod replayed;
pub mod report;

pub use episode::{draw_episode, house_picture};
pub use error::VizError;

/// The prompts of a step's VLM queries, in the order asked, as the trace's request
/// fields hold them (the export's `/vlm` and the report's VLM page show them beside each
/// reply).
pub fn vlm_prompts(trace: &crate::run::Trace, step: u32) -> Vec<&str> {
    trace
        .oracles
        .iter()
        .filter(|m| m.step == step && m.oracle == crate::oracle::OracleKind::Vlm)
        .map(|m| m.request.get("prompt").and_then(serde_json::Value::as_str).unwrap_or(""))
        .collect()
}

/// HTML-escapes text for element content and attribute values.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

pub struct Canvas {
    pub w: usize,
    pub h: usize,
    pub px: Vec<u8>,
    /// Set when some text ran off the canvas: pictures are tested for it ("no text
    /// leaves the image").
    pub clipped_text: bool,
}

impl Canvas {
    pub fn new(w: usize, h: usize, bg: [u8; 3]) -> Self {
        let mut px = vec![0; w * h * 3];
        for p in px.chunks_exact_mut(3) {
            p.copy_from_slice(&bg);
        }
        Canvas { w, h, px, clipped_text: false }
    }
    #[inline]
    pub fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            let i = (y as usize * self.w + x as usize) * 3;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }
    pub fn blend(&mut self, x: i64, y: i64, c: [u8; 3], a: f64) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            let i = (y as usize * self.w + x as usize) * 3;
            for (p, &ck) in self.px[i..i + 3].iter_mut().zip(&c) {
                *p = (*p as f64 * (1.0 - a) + ck as f64 * a) as u8;
            }
        }
    }
    pub fn rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: [u8; 3]) {
        for y in y0.min(y1)..=y0.max(y1) {
            for x in x0.min(x1)..=x0.max(x1) {
                self.put(x, y, c);
            }
        }
    }
    pub fn outline(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: [u8; 3], t: i64) {
        for k in 0..t {
            self.line(x0 + k, y0 + k, x1 - k, y0 + k, c, 1);
            self.line(x0 + k, y1 - k, x1 - k, y1 - k, c, 1);
            self.line(x0 + k, y0 + k, x0 + k, y1 - k, c, 1);
            self.line(x1 - k, y0 + k, x1 - k, y1 - k, c, 1);
        }
    }
    pub fn disc(&mut self, cx: i64, cy: i64, r: i64, c: [u8; 3]) {
        for dy in -r..=r {
            for dx in -r..=r {
                if dx * dx + dy * dy <= r * r {
                    self.put(cx + dx, cy + dy, c);
                }
            }
        }
    }
    /// Bresenham line of thickness `t`.
    pub fn line(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: [u8; 3], t: i64) {
        let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
        let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
        let (mut x, mut y, mut err) = (x0, y0, dx + dy);
        loop {
            if t <= 1 {
                self.put(x, y, c);
            } else {
                self.disc(x, y, t / 2, c);
            }
            if x == x1 && y == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x += sx;
            }
            if e2 <= dx {
                err += dx;
                y += sy;
            }
        }
    }
    /// The width in pixels of `s` drawn at `scale`.
    pub fn text_width(s: &str, scale: i64) -> i64 {
        s.chars().count() as i64 * 8 * scale
    }
    pub fn text(&mut self, x: i64, y: i64, s: &str, c: [u8; 3], scale: i64) {
        use font8x8::UnicodeFonts;
        if x < 0 || y < 0 || x + Self::text_width(s, scale) > self.w as i64 || y + 8 * scale > self.h as i64 {
            self.clipped_text = true;
        }
        let mut cx = x;
        for ch in s.chars() {
            if let Some(g) = font8x8::BASIC_FONTS.get(ch) {
                for (row, bits) in g.iter().enumerate() {
                    for col in 0..8 {
                        if bits & (1 << col) != 0 {
                            self.rect(
                                cx + col * scale,
                                y + row as i64 * scale,
                                cx + col * scale + scale - 1,
                                y + row as i64 * scale + scale - 1,
                                c,
                            );
                        }
                    }
                }
            }
            cx += 8 * scale;
        }
    }
    /// Copies the first `rows` rows of `col` to column `x` on, growing this canvas (with
    /// `bg`) when `col`'s rows reach below it: a legend drawn apart, then set beside.
    pub fn paste_column(&mut self, col: &Canvas, x: usize, rows: usize, bg: [u8; 3]) {
        let rows = rows.min(col.h);
        if rows > self.h {
            let extra = rows - self.h;
            for _ in 0..extra * self.w {
                self.px.extend_from_slice(&bg);
            }
            self.h = rows;
        }
        let n = col.w.min(self.w.saturating_sub(x));
        for y in 0..rows {
            let (src, dst) = (y * col.w * 3, (y * self.w + x) * 3);
            self.px[dst..dst + n * 3].copy_from_slice(&col.px[src..src + n * 3]);
        }
        self.clipped_text |= col.clipped_text;
    }
    pub fn save_png(&self, path: &Path) -> Result<(), VizError> {
        let f = std::fs::File::create(path).map_err(|source| VizError::File { path: path.to_path_buf(), source })?;
        self.write_png(std::io::BufWriter::new(f)).map_err(|e| VizError::Encode { path: path.to_path_buf(), reason: e.to_string() })
    }
    /// The picture as PNG bytes.
    pub fn png_bytes(&self) -> Vec<u8> {
        let mut v = Vec::new();
        // Writing into memory fails only on an impossible size; the bytes are then empty.
        let _ = self.write_png(&mut v);
        v
    }
    fn write_png(&self, w: impl std::io::Write) -> Result<(), png::EncodingError> {
        let mut enc = png::Encoder::new(w, self.w as u32, self.h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header()?;
        wr.write_image_data(&self.px)?;
        wr.finish()
    }
}

/// World (metres) → canvas pixels, y up.
#[derive(Clone, Copy)]
pub struct View {
    pub scale: f64,
    pub ox: f64,
    pub oy: f64,
    pub height_m: f64,
    pub margin: f64,
}

impl View {
    pub fn for_house(h: &House, scale: f64) -> View {
        View { scale, ox: -0.3, oy: -0.3, height_m: h.height + 0.6, margin: 30.0 }
    }
    pub fn px(&self, x: f64, y: f64) -> (i64, i64) {
        (((x - self.ox) * self.scale + self.margin) as i64, ((self.height_m - (y - self.oy)) * self.scale + self.margin) as i64)
    }
}

pub(crate) fn lighten(c: [u8; 3], k: f64) -> [u8; 3] {
    [
        (c[0] as f64 + (255.0 - c[0] as f64) * k) as u8,
        (c[1] as f64 + (255.0 - c[1] as f64) * k) as u8,
        (c[2] as f64 + (255.0 - c[2] as f64) * k) as u8,
    ]
}

/// The house's legend (object classes, room floors) from `y` down; returns the y below.
pub fn house_legend(c: &mut Canvas, lx: i64, mut ly: i64) -> i64 {
    for cl in ObjectClass::ALL {
        c.rect(lx, ly, lx + 12, ly + 9, cl.color());
        c.outline(lx, ly, lx + 12, ly + 9, [20, 20, 20], 1);
        let tag = if cl.target().is_some() { " (target)" } else { "" };
        c.text(lx + 18, ly + 1, &format!("{}{tag}", cl.as_str()), [0, 0, 0], 1);
        ly += 14;
    }
    ly += 6;
    for rt in RoomType::ALL {
        c.rect(lx, ly, lx + 12, ly + 9, lighten(rt.floor_color(), 0.45));
        c.text(lx + 18, ly + 1, &rt.as_str().replace('_', " "), [0, 0, 0], 1);
        ly += 14;
    }
    ly
}

/// Draws the house: floors by room type, walls, door frames, objects by class, and a
/// legend in a column `legend_w` wide on the right.
pub fn draw_house(house: &House, scale: f64, legend_w: usize) -> (Canvas, View) {
    let v = View::for_house(house, scale);
    let w = ((house.width + 0.6) * scale + 2.0 * v.margin) as usize + legend_w;
    let h = ((house.height + 0.6) * scale + 2.0 * v.margin) as usize;
    let mut c = Canvas::new(w, h, [250, 250, 250]);
    for r in &house.rooms {
        let (x0, y0) = v.px(r.rect.x0, r.rect.y1);
        let (x1, y1) = v.px(r.rect.x1, r.rect.y0);
        c.rect(x0, y0, x1, y1, lighten(r.kind.floor_color(), 0.45));
    }
    for p in &house.prisms {
        let (x0, y0) = v.px(p.rect.x0, p.rect.y1);
        let (x1, y1) = v.px(p.rect.x1, p.rect.y0);
        match p.material {
            Material::Wall => c.rect(x0, y0, x1, y1, [60, 60, 60]),
            Material::DoorFrame if p.z0 > 0.0 => {}
            Material::DoorFrame => c.rect(x0, y0, x1, y1, [180, 180, 180]),
            Material::Object(_) => {}
        }
    }
    // Objects: larger first so a tv on its stand stays visible.
    let mut objs: Vec<_> = house.objects.iter().collect();
    objs.sort_by(|a, b| b.rect.area().total_cmp(&a.rect.area()).then(a.id.cmp(&b.id)));
    for o in objs {
        let (x0, y0) = v.px(o.rect.x0, o.rect.y1);
        let (x1, y1) = v.px(o.rect.x1, o.rect.y0);
        c.rect(x0, y0, x1, y1, o.class.color());
        c.outline(x0, y0, x1, y1, [20, 20, 20], 1);
    }
    (c, v)
}
