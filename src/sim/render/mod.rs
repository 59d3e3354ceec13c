//! The simulated pinhole RGB-D camera: a column ray caster over vertical prisms.
//!
//! Every image column is one horizontal direction, so the 2-D ray of a column is
//! intersected once with every prism (slab test), the hits are sorted by distance, and
//! each pixel of the column then walks that short list with its own vertical slope
//! `z(r) = h + r·w/n`: a side face is hit when `z` at entry lies inside the prism's height
//! range, a top (or bottom) face when the ray crosses the prism's top (bottom) inside it;
//! otherwise the floor or the ceiling. The cost is O(columns × prisms + pixels × hits)
//! plus the shading; a pixel on a side face that repeats the one above it in every input
//! of the shading model (same face, same texture cell) repeats its colour without
//! shading it again ([`SideMemo`]) — most of a frame indoors is walls. Figures in
//! docs/performance.md.
//!
//! [`reference::Reference`] (tests only) is the renderer before that memo, one shading
//! per pixel: the tests pin this one to it, byte for byte.
//!
//! Outputs: RGB (shaded, deterministically textured by world position), z-depth clipped
//! to the camera's range as Habitat reports it, and the semantic image.

use crate::math::{cos, sin, Pose2};
use crate::oracle::env::{CameraSpec, Frame};
use crate::sim::category::{FloorPattern, RoomType, Semantic};
use crate::sim::house::{Material, CEILING_HEIGHT};
use crate::sim::scene::Scene;

#[cfg(test)]
pub(crate) mod reference;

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
    cols: Columns,
    memo: Vec<SideMemo>,
}

/// Pass 1's output: every column's 2-D ray and its sorted prism hits.
#[derive(Default)]
struct Columns {
    /// Every column's sorted hits, flattened; `starts[u]..starts[u + 1]` is column u.
    hits: Vec<Hit>,
    starts: Vec<usize>,
    /// Per column: the 2-D direction (dx, dy) and n = |(1, l)|.
    dirs: Vec<(f64, f64, f64)>,
    inv_n: Vec<f64>,
}

impl Columns {
    /// Pass 1, per column: intersect its 2-D ray with every prism, sort the hits, drop
    /// those behind the first floor-to-ceiling prism.
    fn cast(&mut self, scene: &Scene, cam: &CameraSpec, pose: &Pose2) {
        let f = cam.focal();
        let cx = cam.cx();
        let (s, c) = (sin(pose.yaw), cos(pose.yaw));
        self.hits.clear();
        self.starts.clear();
        self.dirs.clear();
        self.inv_n.clear();
        for u in 0..cam.width as usize {
            let l = (cx - (u as f64 + 0.5)) / f;
            let n = (1.0 + l * l).sqrt();
            let dx = (c - s * l) / n;
            let dy = (s + c * l) / n;
            self.dirs.push((dx, dy, n));
            self.inv_n.push(1.0 / n);
            let start = self.hits.len();
            self.starts.push(start);
            for (i, p) in scene.house.prisms.iter().enumerate() {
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
    }
}

/// A column's last side-face pixel: what it drew, and what it depended on.
///
/// A pixel on a prism's side face is at the face's entry distance `t_in` whatever its
/// row, so its hit point's x and y, the range attenuation, the face's material, light and
/// room, and the depth are the same for every row of the column that meets that face;
/// only the height z changes, and the texture reads z only through its lattice cell (and,
/// for walls, whether z is below the skirting at 0.1 m). So the pixel is a function of
/// (hit, z cell, skirting) and a row that repeats the key repeats the pixel.
#[derive(Clone, Copy, Default)]
struct SideMemo {
    /// 1 + the hit's index in `hits`; 0: none yet.
    hit: usize,
    /// The z cell as the interval `lo ≤ z·scale < hi` (`lo` = the cell index, `hi` =
    /// `lo + 1`): testing the interval is testing `qi(z, cell) == index`, without
    /// computing the index.
    lo: f64,
    hi: f64,
    scale: f64,
    skirting: bool,
    rgb: [u8; 3],
    sem: u32,
    depth: f32,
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
        let cy = cam.cy();
        let ch = cam.height_m;
        let semantic = out.semantic.get_or_insert_with(|| vec![0; w * h]);
        // Pass 1, per column.
        self.cols.cast(scene, cam, pose);
        self.memo.clear();
        self.memo.resize(w, SideMemo::default());
        let (lo, hi) = (cam.min_depth as f32, cam.max_depth as f32);
        // Pass 2, row-major (the order the buffers are laid out in): walk each pixel's
        // column hits with the row's vertical slope, then shade.
        for v in 0..h {
            let wv = (cy - (v as f64 + 0.5)) / f;
            // Reciprocals once per row and column: the per-pixel path only multiplies.
            let inv_wv = if wv != 0.0 { 1.0 / wv } else { f64::INFINITY };
            for u in 0..w {
                let (dx, dy, n) = self.cols.dirs[u];
                let k = wv * self.cols.inv_n[u];
                let start = self.cols.starts[u];
                let (r, surf, at) = walk(&self.cols.hits[start..self.cols.starts[u + 1]], ch, k, n, inv_wv);
                let r = if r.is_finite() { r } else { 1e3 };
                let pz = ch + k * r;
                let i = v * w + u;
                let side = match surf {
                    Surface::Side(m, _) => Some((start + at + 1, m)),
                    _ => None,
                };
                let memo = &mut self.memo[u];
                if let Some((hit, m)) = side {
                    let q = pz * memo.scale;
                    if memo.hit == hit && q >= memo.lo && q < memo.hi && memo.skirting == (m == Material::Wall && pz < 0.1) {
                        out.depth[i] = memo.depth;
                        semantic[i] = memo.sem;
                        out.rgb[3 * i..3 * i + 3].copy_from_slice(&memo.rgb);
                        continue;
                    }
                }
                let px = pose.x + dx * r;
                let py = pose.y + dy * r;
                let (sem, rgb) = shade(scene, surf, px, py, pz, dx, dy, r);
                let depth = ((r * self.cols.inv_n[u]) as f32).clamp(lo, hi);
                let sem = sem.encode();
                if let Some((hit, m)) = side {
                    let (cell, scale) = side_cell(m);
                    let lo = qi(pz, cell) as f64;
                    *memo = SideMemo { hit, lo, hi: lo + 1.0, scale, skirting: m == Material::Wall && pz < 0.1, rgb, sem, depth };
                }
                out.depth[i] = depth;
                semantic[i] = sem;
                out.rgb[3 * i..3 * i + 3].copy_from_slice(&rgb);
            }
        }
    }
}

/// The lattice cell size of z that a side face's texture reads (see [`material`]), and
/// the multiplier [`qi`] turns it into: with the hit and the skirting test (a wall's
/// z < 0.1), everything a side-face pixel depends on.
#[inline]
fn side_cell(m: Material) -> (f64, f64) {
    match m {
        Material::Wall => (0.04, 1.0 / 0.04),
        Material::DoorFrame => (0.03, 1.0 / 0.03),
        Material::Object(_) => (0.05, 1.0 / 0.05),
    }
}

/// The shading model at a hit point: [`material`], attenuated with the range, as colour.
#[allow(clippy::too_many_arguments)]
#[inline]
fn shade(scene: &Scene, surf: Surface, x: f64, y: f64, z: f64, dx: f64, dy: f64, r: f64) -> (Semantic, [u8; 3]) {
    let atten = 1.0 / (1.0 + 0.05 * r);
    let (sem, base, light, tex) = material(scene, surf, x, y, z, dx, dy);
    let k = (light * atten * tex) as f32;
    (sem, [channel(base[0], k), channel(base[1], k), channel(base[2], k)])
}

/// A colour channel scaled by the brightness factor: `trunc(c·k)` saturated to 0–255,
/// exactly `((c as f32 * k) as i32).clamp(0, 255)` (NaN gives 0 both ways) in three
/// instructions instead of a saturating conversion and a clamp.
#[inline]
// Not `clamp`: it keeps a NaN, which `max` turns into 0 (and the conversion needs a number).
#[allow(clippy::manual_clamp)]
fn channel(c: u8, k: f32) -> u8 {
    let v = (c as f32 * k).max(0.0).min(255.0);
    // SAFETY: `v` is a number in [0, 255] (`max` returns 0 for NaN), so its truncation
    // fits in a u8.
    unsafe { v.to_int_unchecked::<u8>() }
}

/// The first surface a pixel's ray meets, its distance along the column and the index of
/// its hit: walk the column's sorted hits with the row's vertical slope `k`; the floor or
/// ceiling when none is met before it.
#[inline]
fn walk(hits: &[Hit], ch: f64, k: f64, n: f64, inv_wv: f64) -> (f64, Surface, usize) {
    // Distance along the column where z = target, i.e. (target − h)·n/w.
    let reach = |z: f64| (z - ch) * n * inv_wv;
    let r_plane = if k < 0.0 {
        reach(0.0)
    } else if k > 0.0 {
        reach(CEILING_HEIGHT)
    } else {
        f64::INFINITY
    };
    for (at, p) in hits.iter().enumerate() {
        if p.t_in >= r_plane {
            break;
        }
        let z_in = ch + k * p.t_in;
        if z_in >= p.z0 && z_in <= p.z1 {
            return (p.t_in, Surface::Side(p.material, p.face), at);
        }
        if z_in > p.z1 && k < 0.0 {
            let r_top = reach(p.z1);
            if r_top <= p.t_out {
                return (r_top, Surface::Top(p.material), at);
            }
        } else if z_in < p.z0 && k > 0.0 {
            let r_bot = reach(p.z0);
            if r_bot <= p.t_out {
                return (r_bot, Surface::Bottom(p.material), at);
            }
        }
    }
    (r_plane, if k < 0.0 { Surface::Floor } else { Surface::Ceiling }, hits.len())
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

/// What the surface at a hit point is and how it looks there: its semantic label, base
/// colour, light factor and texture factor (the shading model; [`shade`] attenuates it with
/// range and turns it into a colour).
#[inline]
fn material(scene: &Scene, surf: Surface, x: f64, y: f64, z: f64, dx: f64, dy: f64) -> (Semantic, [u8; 3], f64, f64) {
    match surf {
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
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Poses spread over the house (inside and outside rooms, against walls, every
    /// heading), from a fixed sequence.
    fn poses(scene: &Scene, n: usize) -> Vec<Pose2> {
        let mut state = 0x2545_F491_4F6C_DD1Du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n).map(|_| Pose2::new(next() * scene.house.width, next() * scene.house.height, (next() - 0.5) * 7.0)).collect()
    }

    #[test]
    fn the_memoised_renderer_draws_the_reference_frames_byte_for_byte() {
        let (mut fast, mut slow) = (Renderer::new(), reference::Reference::default());
        for seed in [0u64, 3, 7, 2024] {
            let scene = Scene::generate(seed);
            for (w, h) in [(640, 480), (160, 120), (33, 17)] {
                let cam = CameraSpec::with_resolution(w, h);
                let n = if w == 640 { 6 } else { 40 };
                for pose in poses(&scene, n) {
                    let (mut a, mut b) = (Frame::blank(w, h), Frame::blank(w, h));
                    fast.render(&scene, &cam, &pose, &mut a);
                    slow.render(&scene, &cam, &pose, &mut b);
                    let at = format!("house {seed}, {w}×{h}, pose {pose:?}");
                    assert!(a.rgb == b.rgb, "RGB differs: {at}");
                    assert!(a.depth.iter().map(|d| d.to_bits()).eq(b.depth.iter().map(|d| d.to_bits())), "depth differs: {at}");
                    assert!(a.semantic == b.semantic, "semantics differ: {at}");
                }
            }
        }
    }

    #[test]
    fn a_channel_is_the_saturating_truncation_it_replaces() {
        let old = |c: u8, k: f32| (((c as f32) * k) as i32).clamp(0, 255) as u8;
        let ks = [f32::NAN, -1.0, -0.0, 0.0, 1e-9, 0.3, 0.999_999, 1.0, 1.004, 1.3, 7.0, f32::INFINITY, f32::NEG_INFINITY];
        for c in 0..=255u8 {
            for k in ks.into_iter().chain((0..400).map(|i| i as f32 * 0.003_7)) {
                assert_eq!(channel(c, k), old(c, k), "c = {c}, k = {k}");
            }
        }
    }
}
