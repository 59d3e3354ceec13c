//! Top-down pictures: a house (`render-scene`) and an episode (`run --render DIR`).
//!
//! Drawing is a few raster primitives on an RGB canvas (cells and boxes map to pixel
//! rectangles, paths to lines), text from the `font8x8` bitmap font, PNG encoding by the
//! `png` crate. Pictures are for people; nothing here feeds a decision or a hash.

use crate::eval::episodes::EpisodeSpec;
use crate::eval::results::EpisodeResult;
use crate::math::Pose2;
use crate::run::Artifacts;
use crate::sim::category::{ObjectClass, RoomType};
use crate::sim::house::{House, Material};
use std::path::Path;

pub mod plot;

pub struct Canvas {
    pub w: usize,
    pub h: usize,
    pub px: Vec<u8>,
}

impl Canvas {
    pub fn new(w: usize, h: usize, bg: [u8; 3]) -> Self {
        let mut px = vec![0; w * h * 3];
        for p in px.chunks_exact_mut(3) {
            p.copy_from_slice(&bg);
        }
        Canvas { w, h, px }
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
            for k in 0..3 {
                self.px[i + k] = (self.px[i + k] as f64 * (1.0 - a) + c[k] as f64 * a) as u8;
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
    pub fn text(&mut self, x: i64, y: i64, s: &str, c: [u8; 3], scale: i64) {
        use font8x8::UnicodeFonts;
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
    pub fn save_png(&self, path: &Path) -> Result<(), String> {
        let f = std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut enc = png::Encoder::new(std::io::BufWriter::new(f), self.w as u32, self.h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header().map_err(|e| e.to_string())?;
        wr.write_image_data(&self.px).map_err(|e| e.to_string())?;
        wr.finish().map_err(|e| e.to_string())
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

fn lighten(c: [u8; 3], k: f64) -> [u8; 3] {
    [
        (c[0] as f64 + (255.0 - c[0] as f64) * k) as u8,
        (c[1] as f64 + (255.0 - c[1] as f64) * k) as u8,
        (c[2] as f64 + (255.0 - c[2] as f64) * k) as u8,
    ]
}

const LEGEND_W: usize = 220;

/// Draws the house: floors by room type, walls, door frames, objects by class, a legend.
pub fn draw_house(house: &House, scale: f64) -> (Canvas, View) {
    let v = View::for_house(house, scale);
    let w = ((house.width + 0.6) * scale + 2.0 * v.margin) as usize + LEGEND_W;
    let h = (((house.height + 0.6) * scale + 2.0 * v.margin) as usize).max(430);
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
    for r in &house.rooms {
        let (cx, cy) = r.rect.center();
        let (px, py) = v.px(cx, cy);
        let name = r.kind.as_str().replace('_', " ");
        c.text(px - (name.len() as i64 * 4), py - 4, &name, [40, 40, 40], 1);
    }
    // Legend.
    let lx = (w - LEGEND_W + 10) as i64;
    let mut ly = 20i64;
    c.text(lx, ly, &format!("house seed {}", house.seed), [0, 0, 0], 1);
    ly += 14;
    c.text(lx, ly, "(builtin, simulated)", [90, 90, 90], 1);
    ly += 20;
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
    (c, v)
}

/// Draws an episode: the house dimmed, the agent's obstacle map, explored area tinted by
/// the value map, frontier cells, the true path, start, end, and every target instance.
pub fn draw_episode(spec: &EpisodeSpec, result: &EpisodeResult, art: &Artifacts) -> Result<Canvas, String> {
    let scene = art.scene.as_ref().ok_or("this world has no house to draw (pictures need the builtin world)")?;
    let house = &scene.house;
    let scale = 50.0;
    let (mut c, v) = draw_house(house, scale);
    // Dim the house so the agent's view stands out.
    let house_w = c.w - LEGEND_W;
    for y in 0..c.h {
        for x in 0..house_w {
            c.blend(x as i64, y as i64, [255, 255, 255], 0.45);
        }
    }
    let agent = &art.agent;
    let geo = agent.map.geo;
    let to_world = |lx: f64, ly: f64| {
        let p = art.start.compose(&Pose2::new(lx, ly, 0.0));
        (p.x, p.y)
    };
    let cell_px = (geo.cell_m * scale).ceil() as i64;
    if let Some(k) = agent.map.known {
        for j in k.j0..=k.j1 {
            for i in k.i0..=k.i1 {
                let idx = j * geo.size + i;
                let (lx, ly) = geo.center_ij(i, j);
                let (wx, wy) = to_world(lx, ly);
                let (px, py) = v.px(wx, wy);
                if agent.map.is_obstacle(idx) {
                    c.rect(px, py, px + cell_px - 1, py + cell_px - 1, [200, 30, 30]);
                } else if agent.frontiers.is_frontier(idx) {
                    c.rect(px, py, px + cell_px - 1, py + cell_px - 1, [0, 190, 220]);
                } else if agent.map.is_explored(idx) {
                    let val = agent.values.value(idx).clamp(0.0, 1.0) as f64;
                    let tint = [(40.0 + 215.0 * val) as u8, (90.0 + 140.0 * val) as u8, (200.0 - 170.0 * val) as u8];
                    for dy in 0..cell_px {
                        for dx in 0..cell_px {
                            c.blend(px + dx, py + dy, tint, 0.35);
                        }
                    }
                }
            }
        }
    }
    for o in house.objects_of(ObjectClass::of(spec.target)) {
        let (x0, y0) = v.px(o.rect.x0, o.rect.y1);
        let (x1, y1) = v.px(o.rect.x1, o.rect.y0);
        c.outline(x0 - 3, y0 - 3, x1 + 3, y1 + 3, [220, 0, 200], 3);
    }
    for w in art.true_path.windows(2) {
        let (a, b) = (v.px(w[0].x, w[0].y), v.px(w[1].x, w[1].y));
        c.line(a.0, a.1, b.0, b.1, [230, 60, 0], 3);
    }
    let (sx, sy) = v.px(art.start.x, art.start.y);
    c.disc(sx, sy, 6, [0, 160, 0]);
    let (hx, hy) = v.px(art.start.x + 0.4 * crate::math::cos(art.start.yaw), art.start.y + 0.4 * crate::math::sin(art.start.yaw));
    c.line(sx, sy, hx, hy, [0, 120, 0], 3);
    if let Some(end) = art.true_path.last() {
        let (ex, ey) = v.px(end.x, end.y);
        c.line(ex - 6, ey - 6, ex + 6, ey + 6, [0, 0, 0], 3);
        c.line(ex - 6, ey + 6, ex + 6, ey - 6, [0, 0, 0], 3);
    }
    let lx = (c.w - LEGEND_W + 10) as i64;
    let mut ly = c.h as i64 - 150;
    let lines = [
        format!("{}", result.id),
        format!("target {} / {}", spec.target, result.policy),
        format!("{} SPL {:.2}", if result.success { "SUCCESS" } else { "FAILURE" }, result.spl),
        format!("steps {} path {:.1} m", result.steps, result.path_length),
        format!("dtg {:.2} m", result.distance_to_goal),
    ];
    for l in lines {
        c.text(lx, ly, &l, [0, 0, 0], 1);
        ly += 13;
    }
    let keys: [([u8; 3], &str); 4] =
        [([230, 60, 0], "path"), ([200, 30, 30], "obstacles (agent)"), ([0, 190, 220], "frontiers"), ([220, 0, 200], "target instances")];
    for (col, name) in keys {
        c.rect(lx, ly, lx + 12, ly + 8, col);
        c.text(lx + 18, ly, name, [0, 0, 0], 1);
        ly += 12;
    }
    Ok(c)
}
