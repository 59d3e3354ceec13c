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

use crate::math::{cos, mix64, sin, Pose2};
use crate::oracle::env::{CameraSpec, Frame};
use crate::sim::category::{FloorPattern, RoomType, Semantic};
use crate::sim::house::{Material, CEILING_HEIGHT};
use crate::sim::scene::Scene;

#[derive(Clone, Copy)]
struct Hit {
    t_in: f64,
    t_out: f64,
    prism: u32,
    /// Entry face: 0 = a face of constant x, 1 = of constant y.
    face: u8,
}

/// Reusable scratch buffers, so rendering allocates nothing per frame.
#[derive(Default)]
pub struct Renderer {
    hits: Vec<Hit>,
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
        for u in 0..w {
            let l = (cx - (u as f64 + 0.5)) / f;
            let n = (1.0 + l * l).sqrt();
            let dx = (c - s * l) / n;
            let dy = (s + c * l) / n;
            self.hits.clear();
            for (i, p) in prisms.iter().enumerate() {
                if let Some((t_in, t_out, face)) = slab(pose.x, pose.y, dx, dy, &p.rect) {
                    self.hits.push(Hit { t_in, t_out, prism: i as u32, face });
                }
            }
            self.hits.sort_unstable_by(|a, b| a.t_in.total_cmp(&b.t_in).then(a.prism.cmp(&b.prism)));
            // Nothing behind the first floor-to-ceiling prism can be seen.
            if let Some(k) = self.hits.iter().position(|hh| {
                let p = &prisms[hh.prism as usize];
                p.z0 <= 0.0 && p.z1 >= CEILING_HEIGHT
            }) {
                self.hits.truncate(k + 1);
            }
            for v in 0..h {
                let wv = (cy - (v as f64 + 0.5)) / f;
                let k = wv / n;
                let r_plane = if k < 0.0 {
                    -ch / k
                } else if k > 0.0 {
                    (CEILING_HEIGHT - ch) / k
                } else {
                    f64::INFINITY
                };
                let mut hit: Option<(f64, Surface)> = None;
                for hh in &self.hits {
                    if hh.t_in >= r_plane {
                        break;
                    }
                    let p = &prisms[hh.prism as usize];
                    let z_in = ch + k * hh.t_in;
                    if z_in >= p.z0 && z_in <= p.z1 {
                        hit = Some((hh.t_in, Surface::Side(p.material, hh.face)));
                        break;
                    }
                    if z_in > p.z1 && k < 0.0 {
                        let r_top = (p.z1 - ch) / k;
                        if r_top <= hh.t_out {
                            hit = Some((r_top, Surface::Top(p.material)));
                            break;
                        }
                    } else if z_in < p.z0 && k > 0.0 {
                        let r_bot = (p.z0 - ch) / k;
                        if r_bot <= hh.t_out {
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
                out.depth[i] = ((r / n) as f32).clamp(cam.min_depth as f32, cam.max_depth as f32);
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

/// Deterministic value noise in [−1, 1] from integer lattice coordinates.
#[inline]
fn noise(a: i64, b: i64, salt: u64) -> f64 {
    let h = mix64((a as u64).wrapping_mul(0x9E37_79B9) ^ (b as u64).wrapping_mul(0xC2B2_AE35).rotate_left(17) ^ salt);
    (h >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
}

#[inline]
fn qi(v: f64, cell: f64) -> i64 {
    crate::math::floor(v / cell) as i64
}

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
    let k = light * atten * tex;
    let px = |c: u8| ((c as f64) * k).clamp(0.0, 255.0) as u8;
    (sem, [px(base[0]), px(base[1]), px(base[2])])
}

fn floor_texture(p: FloorPattern, x: f64, y: f64) -> f64 {
    match p {
        FloorPattern::Planks => {
            let plank = qi(y, 0.2);
            let seam = (y / 0.2 - crate::math::floor(y / 0.2)) < 0.06;
            let board = qi(x + plank as f64 * 0.37, 1.2);
            1.0 + 0.10 * noise(plank, board, 3) + 0.03 * noise(qi(x, 0.02), plank, 5) - if seam { 0.25 } else { 0.0 }
        }
        FloorPattern::Tiles => {
            let fx = x / 0.3 - crate::math::floor(x / 0.3);
            let fy = y / 0.3 - crate::math::floor(y / 0.3);
            let grout = fx < 0.05 || fy < 0.05;
            1.0 + 0.05 * noise(qi(x, 0.3), qi(y, 0.3), 19) - if grout { 0.35 } else { 0.0 }
        }
        FloorPattern::Carpet => 1.0 + 0.08 * noise(qi(x, 0.02), qi(y, 0.02), 23),
        FloorPattern::Stone => 1.0 + 0.12 * noise(qi(x, 0.5), qi(y, 0.5), 29) + 0.04 * noise(qi(x, 0.05), qi(y, 0.05), 31),
    }
}
