//! Portable math for everything whose bits reach a decision, a trace or a hash.
//!
//! docs/ARCHITECTURE.md, "Determinism": transcendental functions go through the
//! pure-Rust `libm` crate, never through the platform libm (whose last bits differ between libc versions). `sqrt`,
//! `+ − × ÷` are IEEE-exact and used directly. No `mul_add`.

use serde::{Deserialize, Serialize};

pub const PI: f64 = std::f64::consts::PI;
pub const TAU: f64 = std::f64::consts::TAU;

#[inline]
pub fn sin(x: f64) -> f64 {
    libm::sin(x)
}
#[inline]
pub fn cos(x: f64) -> f64 {
    libm::cos(x)
}
#[inline]
pub fn tan(x: f64) -> f64 {
    libm::tan(x)
}
#[inline]
pub fn atan2(y: f64, x: f64) -> f64 {
    libm::atan2(y, x)
}
#[inline]
pub fn atan(x: f64) -> f64 {
    libm::atan(x)
}

/// `atan2(y, x)`, bit for bit, taking the short way where it can: for a point ahead
/// (finite `x > 0`) and not more than 10¹⁸ times as far aside as ahead, libm's `atan2` returns
/// `±atan(|y / x|)` with the sign of `y` (±0 for ±0), which is `atan(y / x)` since libm's
/// `atan` is odd — so its special-case tests are skipped. Elsewhere it is `atan2`.
/// Pinned to `atan2` by the property test `atan2_ahead_is_atan2`.
#[inline]
pub fn atan2_ahead(y: f64, x: f64) -> f64 {
    if x > 0.0 && x < f64::INFINITY && y.abs() <= x * 1e18 {
        libm::atan(y / x)
    } else {
        libm::atan2(y, x)
    }
}
#[inline]
pub fn exp(x: f64) -> f64 {
    libm::exp(x)
}
#[inline]
pub fn ln(x: f64) -> f64 {
    libm::log(x)
}
#[inline]
pub fn floor(x: f64) -> f64 {
    libm::floor(x)
}
/// `q as i64` — truncation toward zero, saturating at the ends, NaN to 0 — written
/// without a saturating conversion, so that a loop of them compiles to vector
/// instructions: LLVM lowers a vector of saturating conversions lane by lane, this to a
/// conversion and two selects (test `a_branch_free_truncation_is_the_as_conversion`).
/// The scalar `as` is shorter on its own; use this where lanes run side by side.
#[inline(always)]
pub fn trunc_i64_lanes(q: f64) -> i64 {
    const LIMIT: f64 = (1u64 << 63) as f64;
    let (big, small) = (q >= LIMIT, q < -LIMIT);
    let inside = if q.is_nan() | big | small { 0.0 } else { q };
    // SAFETY: `inside` is a number in [−2^63, 2^63), whose truncation fits an i64.
    let t = unsafe { inside.to_int_unchecked::<i64>() };
    if big {
        i64::MAX
    } else if small {
        i64::MIN
    } else {
        t
    }
}

#[inline]
pub fn expf(x: f32) -> f32 {
    libm::expf(x)
}
#[inline]
pub fn cosf(x: f32) -> f32 {
    libm::cosf(x)
}
#[inline]
pub fn atanf(x: f32) -> f32 {
    libm::atanf(x)
}

/// Wraps an angle into (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let mut a = a % TAU;
    if a > PI {
        a -= TAU;
    } else if a <= -PI {
        a += TAU;
    }
    a
}

pub fn deg(d: f64) -> f64 {
    d * PI / 180.0
}

/// A planar pose: position in metres, heading in radians (0 = +x, counter-clockwise).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

impl Pose2 {
    pub fn new(x: f64, y: f64, yaw: f64) -> Self {
        Self { x, y, yaw }
    }
    /// Expresses the world pose `p` in the frame of `self` (used for odometry relative to
    /// the episode start, as Habitat's GPS+compass sensor does).
    pub fn relative(&self, p: &Pose2) -> Pose2 {
        let (s, c) = (sin(self.yaw), cos(self.yaw));
        let dx = p.x - self.x;
        let dy = p.y - self.y;
        Pose2 { x: c * dx + s * dy, y: -s * dx + c * dy, yaw: wrap_angle(p.yaw - self.yaw) }
    }
    /// The inverse of [`Pose2::relative`]: a pose given in `self`'s frame, in the world.
    pub fn compose(&self, local: &Pose2) -> Pose2 {
        let (s, c) = (sin(self.yaw), cos(self.yaw));
        Pose2 { x: self.x + c * local.x - s * local.y, y: self.y + s * local.x + c * local.y, yaw: wrap_angle(self.yaw + local.yaw) }
    }
    pub fn dist(&self, o: &Pose2) -> f64 {
        ((self.x - o.x) * (self.x - o.x) + (self.y - o.y) * (self.y - o.y)).sqrt()
    }
}

/// SplitMix64 finalizer: a cheap, portable integer hash for procedural texture noise.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Hex sha256 of bytes.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    hex::encode(sha2::Sha256::digest(bytes))
}

/// A seeded ChaCha generator derived from a label and a seed, so independent consumers
/// (the detector, the VLM, odometry noise) never share a stream.
pub fn derived_rng(seed: u64, label: &str) -> rand_chacha::ChaCha8Rng {
    use rand::SeedableRng;
    use sha2::Digest;
    let mut h = sha2::Sha256::new();
    h.update(seed.to_le_bytes());
    h.update(label.as_bytes());
    let d = h.finalize();
    let mut s = [0u8; 32];
    s.copy_from_slice(&d);
    rand_chacha::ChaCha8Rng::from_seed(s)
}

/// A standard normal sample from two uniforms (Box–Muller through libm, so portable).
pub fn normal(rng: &mut impl rand::Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-12);
    let u2: f64 = rng.random::<f64>();
    (-2.0 * ln(u1)).sqrt() * cos(TAU * u2)
}

/// A byte count as people write it: `64 KiB`, `1 MiB`, `1000 bytes`.
pub fn human_bytes(n: u64) -> String {
    match n {
        n if n >= 1 << 30 && n % (1 << 30) == 0 => format!("{} GiB", n >> 30),
        n if n >= 1 << 20 && n % (1 << 20) == 0 => format!("{} MiB", n >> 20),
        n if n >= 1 << 10 && n % (1 << 10) == 0 => format!("{} KiB", n >> 10),
        n => format!("{n} bytes"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn relative_and_compose_are_inverse() {
        let a = Pose2::new(1.0, 2.0, 0.7);
        let p = Pose2::new(-3.0, 0.5, -2.0);
        let r = a.relative(&p);
        let back = a.compose(&r);
        assert!((back.x - p.x).abs() < 1e-12 && (back.y - p.y).abs() < 1e-12);
        assert!((wrap_angle(back.yaw - p.yaw)).abs() < 1e-12);
    }
    proptest::proptest! {
        // The short way is atan2 to the bit: on points at every angle (behind, beside and
        // ahead), at scales far apart, and on the edges atan2 tests for — a zero of either
        // sign, x = 1, the ratio bound, infinities and NaN.
        #[test]
        fn atan2_ahead_is_atan2(a in -3.2f64..3.2, r in 1e-300f64..1e300, m in 0usize..11, e in -80i32..80) {
            let (mut y, mut x) = (r * a.sin(), r * a.cos());
            match m {
                0 => y = 0.0,
                1 => y = -0.0,
                2 => x = 1.0,
                3 => y = x * 1e18,
                4 => y = -x * 1e18 * (1.0 + f64::EPSILON),
                5 => y = x * 2f64.powi(e),
                6 => x = f64::INFINITY,
                7 => (x, y) = (f64::INFINITY, y.signum() * f64::INFINITY),
                8 => y = f64::NAN,
                _ => {}
            }
            proptest::prop_assert_eq!(atan2_ahead(y, x).to_bits(), atan2(y, x).to_bits(), "y {} x {}", y, x);
        }
    }

    const TWO_63: f64 = (1u64 << 63) as f64;

    proptest::proptest! {
        // Every bit pattern (numbers of every size and sign, subnormals, infinities, NaNs),
        // and the edges: ±2^63 and their neighbours, halves, zeros of either sign.
        #[test]
        fn a_branch_free_truncation_is_the_as_conversion(bits in proptest::num::u64::ANY, m in 0usize..12) {
            let q = match m {
                0 => TWO_63,
                1 => -TWO_63,
                2 => f64::from_bits(TWO_63.to_bits() - 1),
                3 => f64::from_bits((-TWO_63).to_bits() + 1),
                4 => -f64::from_bits(TWO_63.to_bits() - 1),
                5 => f64::INFINITY,
                6 => f64::NEG_INFINITY,
                7 => -0.0,
                8 => (bits % 2001) as f64 * 0.5 - 500.0,
                _ => f64::from_bits(bits),
            };
            proptest::prop_assert_eq!(trunc_i64_lanes(q), q as i64, "q {}", q);
        }
    }

    #[test]
    fn wrap() {
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5) - 0.5).abs() < 1e-15);
    }
}
