//! The shading model: what a surface looks like at a hit point — its semantic label, base
//! colour, light, texture — attenuated with the range into a colour. Pure functions of the
//! hit (and the scene's rooms); the passes (`mod.rs`, `plane_rows`) decide where they are
//! evaluated, and every pixel is the value these give there.
//!
//! The textures read the world position only through lattice cells ([`qi`]) and value
//! noise on them ([`noise`]); the lattice's floor is taken by [`floor_int`] one pixel at a
//! time, or by [`floor_int_lanes`] in loops that run lanes side by side (the same
//! integers).

use super::column::Surface;
use crate::sim::category::{FloorPattern, RoomType, Semantic};
use crate::sim::house::Material;
use crate::sim::scene::Scene;

/// The shading model at a hit point: [`material`], attenuated with the range, as colour.
// The hit point, the ray and the range, as the model reads them.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(super) fn shade(scene: &Scene, surf: Surface, x: f64, y: f64, z: f64, dx: f64, dy: f64, r: f64) -> (Semantic, [u8; 3]) {
    let (sem, base, light, tex) = material(scene, surf, x, y, z, dx, dy);
    let k = (light * attenuation(r) * tex) as f32;
    (sem, colour(base, k))
}

/// A base colour scaled by the brightness factor `k`, channel by channel.
#[inline]
pub(super) fn colour(base: [u8; 3], k: f32) -> [u8; 3] {
    [channel(base[0], k), channel(base[1], k), channel(base[2], k)]
}

/// The light's fall-off with the range `r`.
#[inline]
pub(super) fn attenuation(r: f64) -> f64 {
    1.0 / (1.0 + 0.05 * r)
}

/// A colour channel scaled by the brightness factor: `trunc(c·k)` saturated to 0–255,
/// exactly `((c as f32 * k) as i32).clamp(0, 255)` (NaN gives 0 both ways) in three
/// instructions instead of a saturating conversion and a clamp.
#[inline]
// Not `clamp`: it keeps a NaN, which `max` turns into 0 (and the conversion needs a number).
#[allow(clippy::manual_clamp)]
pub(super) fn channel(c: u8, k: f32) -> u8 {
    let v = (c as f32 * k).max(0.0).min(255.0);
    // SAFETY: `v` is a number in [0, 255] (`max` returns 0 for NaN), so its truncation
    // fits in a u8.
    unsafe { v.to_int_unchecked::<u8>() }
}

/// Deterministic value noise in [−1, 1] from integer lattice coordinates (one
/// multiply-xorshift round: texture, not cryptography).
#[inline]
pub(super) fn noise(a: i64, b: i64, salt: u64) -> f64 {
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
pub(super) fn qi(v: f64, cell: f64) -> i64 {
    qi_by(floor_int, v, cell)
}

/// [`qi`] with the floor taken by `floor` ([`floor_int`], or [`floor_int_lanes`] in loops
/// that run lanes side by side).
#[inline(always)]
pub(super) fn qi_by(floor: impl Fn(f64) -> i64, v: f64, cell: f64) -> i64 {
    // `cell` is a literal at every call site, so this is one multiply by a constant.
    floor(v * (1.0 / cell))
}

/// floor(v · scale) as an integer (see [`qi`]).
#[inline]
pub(super) fn floor_scaled(v: f64, scale: f64) -> i64 {
    floor_int(v * scale)
}

/// floor(q) as an integer.
#[inline]
pub(super) fn floor_int(q: f64) -> i64 {
    let t = q as i64;
    if (t as f64) > q {
        t.wrapping_sub(1)
    } else {
        t
    }
}

/// [`floor_int`] without a branch or a saturating conversion, for loops that run lanes
/// side by side (`plane`): the same integer for every `q` (test
/// `the_lanes_floor_is_the_floor`), in instructions that vectorise.
#[inline(always)]
pub(super) fn floor_int_lanes(q: f64) -> i64 {
    let t = crate::math::trunc_i64_lanes(q);
    t.wrapping_sub(((t as f64) > q) as i64)
}

/// What the surface at a hit point is and how it looks there: its semantic label, base
/// colour, light factor and texture factor (the shading model; [`shade`] attenuates it with
/// range and turns it into a colour).
#[inline(always)]
pub(super) fn material(scene: &Scene, surf: Surface, x: f64, y: f64, z: f64, dx: f64, dy: f64) -> (Semantic, [u8; 3], f64, f64) {
    match surf {
        Surface::Floor => {
            let room = scene.room_type_at(x, y).unwrap_or(RoomType::Hallway);
            (Semantic::Floor { room }, room.floor_color(), FLOOR_LIGHT, floor_texture(room.floor_pattern(), x, y))
        }
        Surface::Ceiling => (Semantic::Ceiling, CEILING_COLOUR, CEILING_LIGHT, 1.0 + 0.02 * noise(qi(x, 0.1), qi(y, 0.1), 7)),
        _ => {
            let face = Face::new(scene, surf, x, y, dx, dy);
            (face.sem, face.base, face.light, face.tex(floor_scaled(z, face.z_scale), z))
        }
    }
}

/// A prism's surface at one hit point in x and y, everything of the shading model there
/// but the height: the texture reads the height only through its lattice cell of size
/// `1/z_scale` (and, on a wall, whether it is below the skirting at 0.1 m). So a side
/// face — whose hit point is the same for every row of a column — is this once per
/// column and face, and its texture once per z cell ([`super::Renderer::render`]).
#[derive(Clone, Copy)]
pub(super) struct Face {
    pub(super) sem: Semantic,
    pub(super) base: [u8; 3],
    pub(super) light: f64,
    /// The texture: `1 + amplitude · noise(along, z cell, salt)`, less 0.25 below the
    /// skirting on walls.
    pub(super) amplitude: f64,
    pub(super) along: i64,
    pub(super) salt: u64,
    pub(super) z_scale: f64,
    pub(super) wall: bool,
}

impl Face {
    /// The surface `surf` (a side, top or bottom of a prism) at (x, y), seen along (dx, dy).
    #[inline]
    pub(super) fn new(scene: &Scene, surf: Surface, x: f64, y: f64, dx: f64, dy: f64) -> Face {
        let m = match surf {
            Surface::Side(m, _) | Surface::Top(m) | Surface::Bottom(m) => m,
            Surface::Floor | Surface::Ceiling => unreachable!("a face is on a prism"),
        };
        // A face of constant x runs along y.
        let along = if matches!(surf, Surface::Side(_, 0)) { y } else { x };
        match m {
            Material::Wall => {
                // The wall's colour is the room it faces: look a few cm back toward the camera.
                let room = scene.room_type_at(x - dx * 0.08, y - dy * 0.08).unwrap_or(RoomType::Hallway);
                let light = match surf {
                    Surface::Side(_, 0) => 0.9,
                    Surface::Side(_, _) => 0.75,
                    _ => 0.95,
                };
                Face {
                    sem: Semantic::Wall { room },
                    base: room.wall_color(),
                    light,
                    amplitude: 0.04,
                    along: qi(along, 0.04),
                    salt: 11,
                    z_scale: 1.0 / 0.04,
                    wall: true,
                }
            }
            _ => {
                let light = match surf {
                    Surface::Top(_) => 1.0,
                    Surface::Bottom(_) => 0.45,
                    Surface::Side(_, 0) => 0.85,
                    _ => 0.68,
                };
                match m {
                    Material::DoorFrame => Face {
                        sem: Semantic::DoorFrame,
                        base: [245, 245, 240],
                        light,
                        amplitude: 0.03,
                        along: qi(x + y, 0.03),
                        salt: 13,
                        z_scale: 1.0 / 0.03,
                        wall: false,
                    },
                    Material::Object(id) => {
                        let o = scene.house.object(id).expect("prism refers to a placed object");
                        let sem = Semantic::Object { class: o.class, instance: id };
                        Face {
                            sem,
                            base: o.class.color(),
                            light,
                            amplitude: 0.07,
                            along: qi(along, 0.05),
                            salt: 17 + id as u64,
                            z_scale: 1.0 / 0.05,
                            wall: false,
                        }
                    }
                    Material::Wall => unreachable!("walls are handled above"),
                }
            }
        }
    }

    /// The texture factor at height `z`, whose cell is `cell` (`floor(z · z_scale)`).
    #[inline]
    pub(super) fn tex(&self, cell: i64, z: f64) -> f64 {
        let t = 1.0 + self.amplitude * noise(self.along, cell, self.salt);
        if self.wall {
            t + if z < 0.1 { -0.25 } else { 0.0 }
        } else {
            t
        }
    }
}

/// The floor's and the ceiling's light factors and the ceiling's colour (the floor's is
/// its room's).
pub(super) const FLOOR_LIGHT: f64 = 0.95;
pub(super) const CEILING_LIGHT: f64 = 0.8;
pub(super) const CEILING_COLOUR: [u8; 3] = [235, 235, 230];

/// The floor's texture factor at (x, y) in a room of pattern `p`.
#[inline(always)]
pub(super) fn floor_texture(p: FloorPattern, x: f64, y: f64) -> f64 {
    floor_texture_by(floor_int, p, x, y)
}

/// [`floor_texture`] with its lattice cells taken by `floor` (every `floor` gives the same
/// integers: [`floor_int`], [`floor_int_lanes`]), inlined (`plane_rows`' loops).
#[inline(always)]
pub(super) fn floor_texture_by(floor: impl Fn(f64) -> i64 + Copy, p: FloorPattern, x: f64, y: f64) -> f64 {
    let qi = |v: f64, cell: f64| qi_by(floor, v, cell);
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

/// The ceiling's texture factor at (x, y) (`floor` as in [`floor_texture_by`]).
#[inline(always)]
pub(super) fn ceiling_texture(floor: impl Fn(f64) -> i64 + Copy, x: f64, y: f64) -> f64 {
    1.0 + 0.02 * noise(qi_by(floor, x, 0.1), qi_by(floor, y, 0.1), 7)
}

#[cfg(test)]
mod tests {
    use super::*;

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

    proptest::proptest! {
        // Every bit pattern, and the edges (±2^63, integers, halves, zeros, infinities).
        #[test]
        fn the_lanes_floor_is_the_floor(bits in proptest::num::u64::ANY, m in 0usize..10) {
            let q = match m {
                0 => (1u64 << 63) as f64,
                1 => -((1u64 << 63) as f64),
                2 => f64::from_bits((-((1u64 << 63) as f64)).to_bits() + 1),
                3 => f64::INFINITY,
                4 => f64::NEG_INFINITY,
                5 => -0.0,
                6 => (bits % 4001) as f64 * 0.5 - 1000.0,
                _ => f64::from_bits(bits),
            };
            proptest::prop_assert_eq!(floor_int_lanes(q), floor_int(q), "q {}", q);
        }
    }
}
