//! The simulated pinhole RGB-D camera: a column ray caster over vertical prisms.
//!
//! Every image column is one horizontal direction, so the 2-D ray of a column is
//! intersected once with every prism (slab test), the hits are sorted by distance, and
//! each pixel of the column then walks that short list with its own vertical slope
//! `z(r) = h + r·w/n`: a side face is hit when `z` at entry lies inside the prism's height
//! range, a top (or bottom) face when the ray crosses the prism's top (bottom) inside it;
//! otherwise the floor or the ceiling. The cost is O(columns × prisms + pixels × hits),
//! which keeps 640×480 well above 200 frames/s on one core (see docs/performance.md).
//!
//! Outputs: RGB (shaded, deterministically textured by world position), z-depth clipped
//! to the camera's range as Habitat reports it, and the semantic image.

use crate::math::{cos, sin, Pose2};
use crate::oracle::env::{CameraSpec, Frame};
use crate::sim::category::{FloorPattern, RoomType, Semantic};
use crate::sim::house::{Material, CEILING_HEIGHT};
use crate::sim::scene::Scene;

#[derive(Clone, Copy)]
struct Hit {
    t_in: f64,
    t_out: f64,
    z0: f64,
    z1: f64,
    material: Material,
    prism: u32,
    /// Entry face: 0 = a face of constant x, 1 = of constant y.
    face: u8,
}

/// Reusable scratch buffers, so rendering allocates nothing per frame.
#[derive(Default)]
pub struct Renderer {
    /// Every column's sorted hits, flattened; `starts[u]..starts[u + 1]` is column u.
    hits: Vec<Hit>,
    starts: Vec<usize>,
    /// Per column: the 2-D direction (dx, dy) and n = |(1, l)|.
    dirs: Vec<(f64, f64, f64)>,
    inv_n: Vec<f64>,
}

impl Renderer {
    pub fn new() -> Self {
        Self::default()
    }

    /// Renders the view from `pose` (world frame; camera at `cam.height_m`) into `out`.
    pub fn render(&mut self, scene: &Scene, cam: &CameraSpec, pose: &Pose2, out: &mut Frame) {
        let (w, h) = (cam.width as usize, cam.height as usize);
        assert_eq!(out.width as usize * out.height as usize, w * h, "frame size must match the camera");
        out.invalidate();
        let f = cam.focal();
        let (cx, cy) = (cam.cx(), cam.cy());
        let ch = cam.height_m;
        let (s, c) = (sin(pose.yaw), cos(pose.yaw));
        let semantic = out.semantic.get_or_insert_with(|| vec![0; w * h]);
        let prisms = &scene.house.prisms;
        // Pass 1, per column: intersect its 2-D ray with every prism, sort the hits.
        self.hits.clear();
        self.starts.clear();
        self.dirs.clear();
        self.inv_n.clear();
        for u in 0..w {
            let l = (cx - (u as f64 + 0.5)) / f;
            let n = (1.0 + l * l).sqrt();
            let dx = (c - s * l) / n;
            let dy = (s + c * l) / n;
            self.dirs.push((dx, dy, n));
            self.inv_n.push(1.0 / n);
            let start = self.hits.len();
            self.starts.push(start);
            for (i, p) in prisms.iter().enumerate() {
                if let Some((t_in, t_out, face)) = slab(pose.x, pose.y, dx, dy, &p.rect) {
                    self.hits.push(Hit { t_in, t_out, z0: p.z0, z1: p.z1, material: p.material, prism: i as u32, face });
                }
            }
            let col = &mut self.hits[start..];
            col.sort_unstable_by(|a, b| a.t_in.total_cmp(&b.t_in).then(a.prism.cmp(&b.prism)));
            // Nothing behind the first floor-to-ceiling prism can be seen.
            if let Some(k) = col.iter().position(|hh| hh.z0 <= 0.0 && hh.z1 >= CEILING_HEIGHT) {
                self.hits.truncate(start + k + 1);
            }
        }
        self.starts.push(self.hits.len());
        // Pass 2, row-major (the order the buffers are laid out in): walk each pixel's
        // column hits with the row's vertical slope.
        for v in 0..h {
            let wv = (cy - (v as f64 + 0.5)) / f;
            // Reciprocals once per row and column: the per-pixel path only multiplies.
            let inv_wv = if wv != 0.0 { 1.0 / wv } else { f64::INFINITY };
            for u in 0..w {
                let (dx, dy, n) = self.dirs[u];
                let k = wv * self.inv_n[u];
                // Distance along the column where z = target, i.e. (target − h)·n/w.
                let reach = |z: f64| (z - ch) * n * inv_wv;
                let r_plane = if k < 0.0 {
                    reach(0.0)
                } else if k > 0.0 {
                    reach(CEILING_HEIGHT)
                } else {
                    f64::INFINITY
                };
                let mut hit: Option<(f64, Surface)> = None;
                for p in &self.hits[self.starts[u]..self.starts[u + 1]] {
                    if p.t_in >= r_plane {
                        break;
                    }
                    let z_in = ch + k * p.t_in;
                    if z_in >= p.z0 && z_in <= p.z1 {
                        hit = Some((p.t_in, Surface::Side(p.material, p.face)));
                        break;
                    }
                    if z_in > p.z1 && k < 0.0 {
                        let r_top = reach(p.z1);
                        if r_top <= p.t_out {
                            hit = Some((r_top, Surface::Top(p.material)));
                            break;
                        }
                    } else if z_in < p.z0 && k > 0.0 {
                        let r_bot = reach(p.z0);
                        if r_bot <= p.t_out {
                            hit = Some((r_bot, Surface::Bottom(p.material)));
                            break;
                        }
                    }
                }
                let (r, surf) = hit.unwrap_or((r_plane, if k < 0.0 { Surface::Floor } else { Surface::Ceiling }));
                let r = if r.is_finite() { r } else { 1e3 };
                let px = pose.x + dx * r;
                let py = pose.y + dy * r;
                let pz = ch + k * r;
                let (sem, rgb) = shade(scene, surf, px, py, pz, dx, dy, r);
                let i = v * w + u;
                out.depth[i] = ((r * self.inv_n[u]) as f32).clamp(cam.min_depth as f32, cam.max_depth as f32);
                semantic[i] = sem.encode();
                out.rgb[3 * i..3 * i + 3].copy_from_slice(&rgb);
            }
        }
    }
}

#[derive(Clone, Copy)]
enum Surface {
    Side(Material, u8),
    Top(Material),
    Bottom(Material),
    Floor,
    Ceiling,
}

/// 2-D ray/rectangle slab test: entry and exit distance along the ray, and the entry face.
#[inline]
fn slab(ox: f64, oy: f64, dx: f64, dy: f64, r: &crate::sim::house::Rect) -> Option<(f64, f64, u8)> {
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    let mut face = 0u8;
    for (axis, o, d, lo, hi) in [(0u8, ox, dx, r.x0, r.x1), (1u8, oy, dy, r.y0, r.y1)] {
        if d.abs() < 1e-12 {
            if o < lo || o > hi {
                return None;
            }
        } else {
            let inv = 1.0 / d;
            let (mut a, mut b) = ((lo - o) * inv, (hi - o) * inv);
            if a > b {
                std::mem::swap(&mut a, &mut b);
            }
            if a > t0 {
                t0 = a;
                face = axis;
            }
            t1 = t1.min(b);
        }
    }
    if t1 < t0 || t1 <= 0.0 {
        return None;
    }
    Some((t0.max(0.0), t1, face))
}

/// Deterministic value noise in [−1, 1] from integer lattice coordinates (one
/// multiply-xorshift round: texture, not cryptography).
#[inline]
fn noise(a: i64, b: i64, salt: u64) -> f64 {
    let mut h = (a as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (b as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ salt.wrapping_mul(0x1656_67B1_9E37_79F9);
    h ^= h >> 29;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 32;
    // 23 bits through an i32: a one-instruction conversion (u64 → f64 is not).
    ((h >> 41) as i32) as f64 * (2.0 / (1u64 << 23) as f64) - 1.0
}

/// floor(v / cell) as an integer: exact (truncation corrected for negatives), no libm call.
#[inline]
fn qi(v: f64, cell: f64) -> i64 {
    // `cell` is a literal at every call site, so this is one multiply by a constant.
    let q = v * (1.0 / cell);
    let t = q as i64;
    if (t as f64) > q {
        t - 1
    } else {
        t
    }
}

/// Eight inputs, one per quantity of the shading model (scene, surface, hit point, ray
/// direction, range): bundling them would only name them twice.
#[allow(clippy::too_many_arguments)]
fn shade(scene: &Scene, surf: Surface, x: f64, y: f64, z: f64, dx: f64, dy: f64, r: f64) -> (Semantic, [u8; 3]) {
    let atten = 1.0 / (1.0 + 0.05 * r);
    let (sem, base, light, tex) = match surf {
        Surface::Floor => {
            let room = scene.room_type_at(x, y).unwrap_or(RoomType::Hallway);
            (Semantic::Floor { room }, room.floor_color(), 0.95, floor_texture(room.floor_pattern(), x, y))
        }
        Surface::Ceiling => (Semantic::Ceiling, [235, 235, 230], 0.8, 1.0 + 0.02 * noise(qi(x, 0.1), qi(y, 0.1), 7)),
        Surface::Side(m, _) | Surface::Top(m) | Surface::Bottom(m) if matches!(m, Material::Wall) => {
            // The wall's colour is the room it faces: look a few cm back toward the camera.
            let room = scene.room_type_at(x - dx * 0.08, y - dy * 0.08).unwrap_or(RoomType::Hallway);
            let light = match surf {
                Surface::Side(_, 0) => 0.9,
                Surface::Side(_, _) => 0.75,
                _ => 0.95,
            };
            let along = if matches!(surf, Surface::Side(_, 0)) { y } else { x };
            let tex = 1.0 + 0.04 * noise(qi(along, 0.04), qi(z, 0.04), 11) + if z < 0.1 { -0.25 } else { 0.0 };
            (Semantic::Wall { room }, room.wall_color(), light, tex)
        }
        Surface::Side(m, _) | Surface::Top(m) | Surface::Bottom(m) => {
            let light = match surf {
                Surface::Top(_) => 1.0,
                Surface::Bottom(_) => 0.45,
                Surface::Side(_, 0) => 0.85,
                _ => 0.68,
            };
            match m {
                Material::DoorFrame => (Semantic::DoorFrame, [245, 245, 240], light, 1.0 + 0.03 * noise(qi(x + y, 0.03), qi(z, 0.03), 13)),
                Material::Object(id) => {
                    let o = scene.house.object(id).expect("prism refers to a placed object");
                    let along = if matches!(surf, Surface::Side(_, 0)) { y } else { x };
                    let tex = 1.0 + 0.07 * noise(qi(along, 0.05), qi(z, 0.05), 17 + id as u64);
                    (Semantic::Object { class: o.class, instance: id }, o.class.color(), light, tex)
                }
                Material::Wall => unreachable!("walls are handled above"),
            }
        }
    };
    let k = (light * atten * tex) as f32;
    let px = |c: u8| (((c as f32) * k) as i32).clamp(0, 255) as u8;
    (sem, [px(base[0]), px(base[1]), px(base[2])])
}

fn floor_texture(p: FloorPattern, x: f64, y: f64) -> f64 {
    match p {
        FloorPattern::Planks => {
            let plank = qi(y, 0.2);
            let seam = (y * 5.0 - plank as f64) < 0.06;
            let board = qi(x + plank as f64 * 0.37, 1.2);
            1.0 + 0.10 * noise(plank, board, 3) + 0.03 * noise(qi(x, 0.02), plank, 5) - if seam { 0.25 } else { 0.0 }
        }
        FloorPattern::Tiles => {
            let fx = x * (1.0 / 0.3) - qi(x, 0.3) as f64;
            let fy = y * (1.0 / 0.3) - qi(y, 0.3) as f64;
            let grout = fx < 0.05 || fy < 0.05;
            1.0 + 0.05 * noise(qi(x, 0.3), qi(y, 0.3), 19) - if grout { 0.35 } else { 0.0 }
        }
        FloorPattern::Carpet => 1.0 + 0.08 * noise(qi(x, 0.02), qi(y, 0.02), 23),
        FloorPattern::Stone => 1.0 + 0.12 * noise(qi(x, 0.5), qi(y, 0.5), 29) + 0.04 * noise(qi(x, 0.05), qi(y, 0.05), 31),
    }
}
