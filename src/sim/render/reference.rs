//! The renderer as it was before its stages were split, kept as the
//! reference the optimised [`super::Renderer`] is pinned to: the same frame, byte for
//! byte, for every pose, camera and house the tests draw.

use super::{shading, Columns, Surface};
use crate::math::Pose2;
use crate::oracle::env::CameraSpec;
use crate::oracle::frame::Frame;
use crate::sim::category::{RoomType, Semantic};
use crate::sim::house::Material;
use crate::sim::house::CEILING_HEIGHT;
use crate::sim::scene::Scene;

/// The one-pass renderer: per pixel, walk the column's hits, then shade.
#[derive(Default)]
pub struct Reference {
    /// Pass 1 is shared: what changed is pass 2, the walk and shading per pixel.
    cols: Columns,
}

impl Reference {
    /// Renders the view from `pose` (world frame; camera at `cam.height_m`) into `out`.
    pub fn render(&mut self, scene: &Scene, cam: &CameraSpec, pose: &Pose2, out: &mut Frame) {
        let (w, h) = (cam.width as usize, cam.height as usize);
        assert_eq!(out.width as usize * out.height as usize, w * h, "frame size must match the camera");
        out.invalidate();
        let f = cam.focal();
        let cy = cam.cy();
        let ch = cam.height_m;
        let semantic = out.semantic.get_or_insert_with(|| vec![0; w * h]);
        self.cols.cast(scene, cam, pose);
        let Columns { hits, starts, dirs, inv_n, .. } = &self.cols;
        // Pass 2, row-major (the order the buffers are laid out in): walk each pixel's
        // column hits with the row's vertical slope.
        for v in 0..h {
            let wv = (cy - (v as f64 + 0.5)) / f;
            // Reciprocals once per row and column: the per-pixel path only multiplies.
            let inv_wv = if wv != 0.0 { 1.0 / wv } else { f64::INFINITY };
            for u in 0..w {
                let (dx, dy, n) = dirs[u];
                let k = wv * inv_n[u];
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
                for p in &hits[starts[u]..starts[u + 1]] {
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
                out.depth[i] = ((r * inv_n[u]) as f32).clamp(cam.min_depth as f32, cam.max_depth as f32);
                semantic[i] = sem.encode();
                out.rgb[3 * i..3 * i + 3].copy_from_slice(&rgb);
            }
        }
    }
}

/// The shading as it was: [`material`], attenuated, and the colour by
/// a saturating conversion and a clamp.
// The signature as it was: this file is the frozen form.
#[allow(clippy::too_many_arguments)]
fn shade(scene: &Scene, surf: Surface, x: f64, y: f64, z: f64, dx: f64, dy: f64, r: f64) -> (Semantic, [u8; 3]) {
    let atten = 1.0 / (1.0 + 0.05 * r);
    let (sem, base, light, tex) = material(scene, surf, x, y, z, dx, dy);
    let k = (light * atten * tex) as f32;
    let px = |c: u8| (((c as f32) * k) as i32).clamp(0, 255) as u8;
    (sem, [px(base[0]), px(base[1]), px(base[2])])
}

/// The shading model as it was, in one function (the renderer's is split into a face's
/// part and a height's part, [`super::shading::Face`]): a surface's semantic label, base colour,
/// light factor and texture factor at a hit point.
fn material(scene: &Scene, surf: Surface, x: f64, y: f64, z: f64, dx: f64, dy: f64) -> (Semantic, [u8; 3], f64, f64) {
    match surf {
        Surface::Floor => {
            let room = scene.room_type_at(x, y).unwrap_or(RoomType::Hallway);
            (Semantic::Floor { room }, room.floor_color(), 0.95, shading::floor_texture(room.floor_pattern(), x, y))
        }
        Surface::Ceiling => {
            (Semantic::Ceiling, [235, 235, 230], 0.8, 1.0 + 0.02 * shading::noise(shading::qi(x, 0.1), shading::qi(y, 0.1), 7))
        }
        Surface::Side(m, _) | Surface::Top(m) | Surface::Bottom(m) if matches!(m, Material::Wall) => {
            // The wall's colour is the room it faces: look a few cm back toward the camera.
            let room = scene.room_type_at(x - dx * 0.08, y - dy * 0.08).unwrap_or(RoomType::Hallway);
            let light = match surf {
                Surface::Side(_, 0) => 0.9,
                Surface::Side(_, _) => 0.75,
                _ => 0.95,
            };
            let along = if matches!(surf, Surface::Side(_, 0)) { y } else { x };
            let tex = 1.0 + 0.04 * shading::noise(shading::qi(along, 0.04), shading::qi(z, 0.04), 11) + if z < 0.1 { -0.25 } else { 0.0 };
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
                Material::DoorFrame => (
                    Semantic::DoorFrame,
                    [245, 245, 240],
                    light,
                    1.0 + 0.03 * shading::noise(shading::qi(x + y, 0.03), shading::qi(z, 0.03), 13),
                ),
                Material::Object(id) => {
                    let o = scene.house.object(id).expect("prism refers to a placed object");
                    let along = if matches!(surf, Surface::Side(_, 0)) { y } else { x };
                    let tex = 1.0 + 0.07 * shading::noise(shading::qi(along, 0.05), shading::qi(z, 0.05), 17 + id as u64);
                    (Semantic::Object { class: o.class, instance: id }, o.class.color(), light, tex)
                }
                Material::Wall => unreachable!("walls are handled above"),
            }
        }
    }
}
