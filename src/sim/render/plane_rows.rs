//! Pass 2's plane pixels, a stretch of a row at a time: the columns of a row whose ray
//! meets the floor or the ceiling with no prism first (their plane runs cover the row)
//! lie side by side in stretches, and a stretch is shaded in loops without a branch, a
//! saturating conversion or a call, which the compiler turns into vector instructions.
//! The loops are compiled for AVX-512 and run where the CPU has it; elsewhere the
//! renderer shades these pixels one by one as before (without AVX-512's 64-bit integer
//! multiplies and conversions the loops are slower than that).
//!
//! The promise: every pixel is the one the renderer's one-by-one path (`shade` at the
//! plane's distance) gives its row and column — the same expressions, in the same order,
//! only laid out as lanes (test `plane_stretches_shade_every_pixel_as_one_pixel_at_a_time`
//! over a million pixels, and whole frames in the renderer's tests, run the loops as
//! compiled for the baseline CPU and, where it has it, for AVX-512). A vector lane rounds
//! as a scalar instruction does (IEEE, one operation at a time; Rust contracts no
//! multiply-add), so the frames are the same bytes on every CPU, whichever path draws
//! them.
//!
//! Why it pays: at 640×480 the plane's pixels are about a tenth of a frame's but, shaded
//! one by one (≈ 230 instructions each: the room lookup, two to four lattice cells, one
//! or two value noises), about a third of the renderer's instructions (docs/performance.md,
//! session 32).

use super::column::{plane, plane_surface};
use super::shading::{
    attenuation, ceiling_texture, colour, floor_int_lanes, floor_texture_by, shade, CEILING_COLOUR, CEILING_LIGHT, FLOOR_LIGHT,
};
use crate::sim::category::{FloorPattern, RoomType, Semantic};
use crate::sim::scene::Scene;

/// The loops' scratch for one stretch (structure of arrays), kept between stretches and
/// frames: a row allocates nothing once it has grown to the frame's width.
#[derive(Default)]
struct Scratch {
    /// The distance along the column, the hit point and its cell of the room lookup grid.
    r: Vec<f64>,
    x: Vec<f64>,
    y: Vec<f64>,
    cell: Vec<usize>,
    /// The room's floor as one word ([`Tables::floor`]) and the texture factor.
    floor: Vec<u64>,
    tex: Vec<f64>,
}

impl Scratch {
    fn size(&mut self, m: usize) {
        for v in [&mut self.r, &mut self.x, &mut self.y, &mut self.tex] {
            v.resize(m, 0.0);
        }
        self.cell.resize(m, 0);
        self.floor.resize(m, 0);
    }
}

/// The view of the row being drawn, as the one-by-one path reads it: the camera's
/// position and height, the row's w and 1/w, the depth range the camera reports, and
/// every column's 1/n (pass 1's, read in place).
#[derive(Clone, Copy)]
pub(super) struct RowView<'a> {
    pub scene: &'a Scene,
    pub px: f64,
    pub py: f64,
    pub ch: f64,
    pub wv: f64,
    pub inv_wv: f64,
    pub lo: f32,
    pub hi: f32,
    pub inv_n: &'a [f64],
}

/// The columns' rays (structure of arrays, per frame: pass 1 keeps them as tuples; their
/// 1/n is pass 1's own, [`RowView::inv_n`]) and which of them draw the plane in the row
/// (a bit each), the scratch, and whether the loops run on this CPU.
pub(super) struct PlaneRows {
    dx: Vec<f64>,
    dy: Vec<f64>,
    n: Vec<f64>,
    bits: Vec<u64>,
    scratch: Scratch,
    tables: Box<Tables>,
    isa: Isa,
}

impl Default for PlaneRows {
    fn default() -> Self {
        PlaneRows {
            dx: Vec::new(),
            dy: Vec::new(),
            n: Vec::new(),
            bits: Vec::new(),
            scratch: Scratch::default(),
            tables: Tables::new(),
            isa: Isa::detect(),
        }
    }
}

/// How the plane's pixels are drawn: one by one (the renderer's own path), or in
/// stretches by the loops compiled for the baseline CPU (tests) or for AVX-512.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum Isa {
    OneByOne,
    #[cfg(test)]
    Baseline,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Isa {
    fn detect() -> Isa {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx512f")
            && std::is_x86_feature_detected!("avx512dq")
            && std::is_x86_feature_detected!("avx512vl")
            && std::is_x86_feature_detected!("avx512bw")
        {
            return Isa::Avx512;
        }
        Isa::OneByOne
    }

    /// Every way this CPU can draw the plane (tests: each gives the same pixels).
    #[cfg(test)]
    pub(super) fn available() -> Vec<Isa> {
        let mut all = vec![Isa::OneByOne, Isa::Baseline];
        #[cfg(target_arch = "x86_64")]
        if Isa::detect() == Isa::Avx512 {
            all.push(Isa::Avx512);
        }
        all
    }
}

impl PlaneRows {
    /// The plane drawn as `isa` says (tests).
    #[cfg(test)]
    pub(super) fn with_isa(isa: Isa) -> Self {
        PlaneRows { isa, ..Self::default() }
    }

    /// Whether the plane's pixels are drawn in stretches here, not one by one.
    #[inline]
    pub(super) fn in_stretches(&self) -> bool {
        self.isa != Isa::OneByOne
    }

    /// A new frame: its columns' rays, no column on the plane.
    pub(super) fn start_frame(&mut self, dirs: &[(f64, f64, f64)]) {
        self.dx.clear();
        self.dy.clear();
        self.n.clear();
        self.dx.extend(dirs.iter().map(|d| d.0));
        self.dy.extend(dirs.iter().map(|d| d.1));
        self.n.extend(dirs.iter().map(|d| d.2));
        self.bits.clear();
        self.bits.resize(dirs.len().div_ceil(64), 0);
    }

    /// Column `u` draws the plane from this row on (`true`), or not.
    #[inline]
    pub(super) fn set(&mut self, u: usize, on_plane: bool) {
        let (word, bit) = (u / 64, 1u64 << (u % 64));
        if on_plane {
            self.bits[word] |= bit;
        } else {
            self.bits[word] &= !bit;
        }
    }

    /// Draws the row's plane columns into the row: each stretch of neighbouring columns
    /// on the plane at once (the floor's where the row looks down, the ceiling's where it
    /// looks up; a stretch that looks both ways, which a camera whose columns all look
    /// forward never gives, one pixel at a time).
    // Not inlined: in the renderer's row loop it would crowd out what that loop inlines.
    #[inline(never)]
    pub(super) fn draw(&mut self, view: &RowView, rgb_row: &mut [u8], depth_row: &mut [f32], sem_row: &mut [u32]) {
        assert!(view.lo <= view.hi, "the camera's depth range is empty");
        let PlaneRows { dx, dy, n, bits, scratch, tables, isa } = self;
        let mut u = 0;
        while let Some((a, b)) = next_stretch(bits, u) {
            u = b;
            let rays = Rays { dx: &dx[a..b], dy: &dy[a..b], n: &n[a..b], inv_n: &view.inv_n[a..b] };
            let looks = rays.inv_n.iter().fold(0u8, |m, &i| m | 1 << (view.wv * i < 0.0) as u8);
            let out = Out { rgb: &mut rgb_row[3 * a..3 * b], depth: &mut depth_row[a..b], sem: &mut sem_row[a..b] };
            match looks {
                0b10 => floor(*isa, tables, scratch, view, rays, out),
                0b01 => run(*isa, Loop::Ceiling, view, rays, out, scratch),
                _ => one_by_one(view, rays, out),
            }
        }
    }
}

/// A floor stretch: its points and rooms, then one texture loop per pattern its rooms
/// show (one, mostly), each over every lane and kept in the lanes of its pattern, then
/// the pixels.
fn floor(isa: Isa, t: &Tables, s: &mut Scratch, view: &RowView, rays: Rays, out: Out) {
    s.size(rays.n.len());
    let none = || Out { rgb: &mut [], depth: &mut [], sem: &mut [] };
    run(isa, Loop::FloorPoints, view, rays, none(), s);
    // The room at each point, by loads (a loop of them does not vectorise), and what the
    // room gives the pixel — its pattern, colour and semantic code — as one word.
    let mut seen = 0u8;
    for (floor, &cell) in s.floor.iter_mut().zip(&s.cell) {
        *floor = t.floor[view.scene.room_code_at(cell) as usize];
        seen |= 1 << pattern_of(*floor);
    }
    for (p, pattern) in PATTERNS.into_iter().enumerate().filter(|&(p, _)| seen & 1 << p != 0) {
        run(isa, Loop::FloorTexture(pattern, p as u8), view, rays, none(), s);
    }
    run(isa, Loop::FloorShade, view, rays, out, s);
}

/// The next stretch of set bits at or after column `from`: `a..b`.
#[inline]
fn next_stretch(bits: &[u64], from: usize) -> Option<(usize, usize)> {
    let first_set = |from: usize, invert: bool| -> Option<usize> {
        let mut w = from / 64;
        let mut word = (bits.get(w)? ^ if invert { u64::MAX } else { 0 }) & (u64::MAX << (from % 64));
        loop {
            if word != 0 {
                return Some(w * 64 + word.trailing_zeros() as usize);
            }
            w += 1;
            word = bits.get(w)? ^ if invert { u64::MAX } else { 0 };
        }
    };
    let a = first_set(from, false)?;
    // The stretch ends at the first clear bit; past the last word, at the bits' end (the
    // frame's width is rounded up to words, and columns past it are never set).
    let b = first_set(a, true).unwrap_or(bits.len() * 64);
    Some((a, b))
}

/// A stretch's rays: direction, forward component, 1/n.
#[derive(Clone, Copy)]
struct Rays<'a> {
    dx: &'a [f64],
    dy: &'a [f64],
    n: &'a [f64],
    inv_n: &'a [f64],
}

/// A stretch's pixels in the row.
struct Out<'a> {
    rgb: &'a mut [u8],
    depth: &'a mut [f32],
    sem: &'a mut [u32],
}

/// A stretch that looks both ways, as the one-by-one path draws it.
fn one_by_one(v: &RowView, rays: Rays, out: Out) {
    for i in 0..rays.n.len() {
        let k = v.wv * rays.inv_n[i];
        let r = plane(v.ch, k, rays.n[i], v.inv_wv);
        let r = if r.is_finite() { r } else { 1e3 };
        let surf = plane_surface(k);
        let (s, shaded) = shade(v.scene, surf, v.px + rays.dx[i] * r, v.py + rays.dy[i] * r, v.ch + k * r, rays.dx[i], rays.dy[i], r);
        out.depth[i] = ((r * rays.inv_n[i]) as f32).clamp(v.lo, v.hi);
        out.sem[i] = s.encode();
        out.rgb[3 * i..3 * i + 3].copy_from_slice(&shaded);
    }
}

/// A room code's floor by table (the code is one [`Scene::room_code_at`] gives; the table
/// covers every u8): one load a pixel for all the room gives it.
struct Tables {
    /// The floor's pattern (its index in [`PATTERNS`], bits 0–7), base colour (red, green
    /// and blue in bits 8–15, 16–23, 24–31) and semantic code (bits 32–63): read back by
    /// [`pattern_of`], [`base_of`] and [`sem_of`].
    floor: [u64; 256],
}

impl Tables {
    fn new() -> Box<Tables> {
        let mut t = Box::new(Tables { floor: [0; 256] });
        for code in 0..256 {
            let room = RoomType::from_code(code as u8).unwrap_or(RoomType::Hallway);
            let pattern = PATTERNS.iter().position(|&p| p == room.floor_pattern()).expect("every pattern is listed") as u64;
            let [r, g, b] = room.floor_color().map(u64::from);
            t.floor[code] = pattern | r << 8 | g << 16 | b << 24 | u64::from(Semantic::Floor { room }.encode()) << 32;
        }
        t
    }
}

/// A floor word's pattern index, base colour and semantic code ([`Tables::floor`]).
#[inline(always)]
fn pattern_of(floor: u64) -> u8 {
    floor as u8
}
#[inline(always)]
fn base_of(floor: u64) -> [u8; 3] {
    [(floor >> 8) as u8, (floor >> 16) as u8, (floor >> 24) as u8]
}
#[inline(always)]
fn sem_of(floor: u64) -> u32 {
    (floor >> 32) as u32
}

/// Every floor pattern.
const PATTERNS: [FloorPattern; 4] = [FloorPattern::Planks, FloorPattern::Tiles, FloorPattern::Carpet, FloorPattern::Stone];

/// The loops, one per stage and surface (each a loop over a stretch's lanes).
#[derive(Clone, Copy)]
enum Loop {
    /// Floor: the distance, the hit point and its room cell.
    FloorPoints,
    /// Floor, points and patterns known: the texture factor of one pattern (and its index
    /// in [`PATTERNS`]) into the lanes of that pattern.
    FloorTexture(FloorPattern, u8),
    /// Floor, textures known: colour, depth and semantic code.
    FloorShade,
    /// Ceiling: the whole pixel.
    Ceiling,
}

/// Runs `which` over a stretch, compiled as `isa` says.
#[inline]
fn run(isa: Isa, which: Loop, v: &RowView, rays: Rays, out: Out, s: &mut Scratch) {
    match isa {
        // Not reached (`draw` is called in stretches only); drawn as the baseline would.
        Isa::OneByOne => body(which, v, rays, out, s),
        #[cfg(test)]
        Isa::Baseline => body(which, v, rays, out, s),
        // SAFETY: `Isa::detect` chose AVX-512 only on a CPU that has these features.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { body_avx512(which, v, rays, out, s) },
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx512bw")]
unsafe fn body_avx512(which: Loop, v: &RowView, rays: Rays, out: Out, s: &mut Scratch) {
    body(which, v, rays, out, s)
}

/// The loops themselves. Every expression is the one-by-one path's (`Renderer::render`'s
/// plane branch, `shade`, `material`), lane by lane.
#[inline(always)]
fn body(which: Loop, v: &RowView, rays: Rays, out: Out, s: &mut Scratch) {
    let m = rays.n.len();
    let (dx, dy, n, inv_n) = (&rays.dx[..m], &rays.dy[..m], &rays.n[..m], &rays.inv_n[..m]);
    match which {
        Loop::FloorPoints => {
            let (r, x, y, cell) = (&mut s.r[..m], &mut s.x[..m], &mut s.y[..m], &mut s.cell[..m]);
            for i in 0..m {
                let d = plane(v.ch, v.wv * inv_n[i], n[i], v.inv_wv);
                let d = if d.is_finite() { d } else { 1e3 };
                r[i] = d;
                x[i] = v.px + dx[i] * d;
                y[i] = v.py + dy[i] * d;
                cell[i] = v.scene.room_cell_lanes(x[i], y[i]);
            }
        }
        // One loop per pattern, so that the pattern is a constant in each (a branch on
        // it would keep the loop from vectorising).
        Loop::FloorTexture(FloorPattern::Planks, p) => floor_texture_lanes(s, m, FloorPattern::Planks, p),
        Loop::FloorTexture(FloorPattern::Tiles, p) => floor_texture_lanes(s, m, FloorPattern::Tiles, p),
        Loop::FloorTexture(FloorPattern::Carpet, p) => floor_texture_lanes(s, m, FloorPattern::Carpet, p),
        Loop::FloorTexture(FloorPattern::Stone, p) => floor_texture_lanes(s, m, FloorPattern::Stone, p),
        Loop::FloorShade => {
            let (r, tex, floor) = (&s.r[..m], &s.tex[..m], &s.floor[..m]);
            let (rgb, depth, sem) = (&mut out.rgb[..3 * m], &mut out.depth[..m], &mut out.sem[..m]);
            // A pixel's three bytes as a chunk: indexed as rgb[3i], rgb[3i + 1] and
            // rgb[3i + 2], the bounds checks stay (LLVM does not prove 3i + 2 < 3m), and a
            // loop with them is not vectorised.
            for (i, px) in rgb.chunks_exact_mut(3).enumerate() {
                let b = (FLOOR_LIGHT * attenuation(r[i]) * tex[i]) as f32;
                px.copy_from_slice(&colour(base_of(floor[i]), b));
                depth[i] = clamp((r[i] * inv_n[i]) as f32, v.lo, v.hi);
                sem[i] = sem_of(floor[i]);
            }
        }
        Loop::Ceiling => {
            let (rgb, depth, sem) = (&mut out.rgb[..3 * m], &mut out.depth[..m], &mut out.sem[..m]);
            let code = Semantic::Ceiling.encode();
            // The pixel's bytes as a chunk, as in `FloorShade`.
            for (i, px) in rgb.chunks_exact_mut(3).enumerate() {
                let d = plane(v.ch, v.wv * inv_n[i], n[i], v.inv_wv);
                let d = if d.is_finite() { d } else { 1e3 };
                let (x, y) = (v.px + dx[i] * d, v.py + dy[i] * d);
                let tex = ceiling_texture(floor_int_lanes, x, y);
                let b = (CEILING_LIGHT * attenuation(d) * tex) as f32;
                px.copy_from_slice(&colour(CEILING_COLOUR, b));
                depth[i] = clamp((d * inv_n[i]) as f32, v.lo, v.hi);
                sem[i] = code;
            }
        }
    }
}

/// The texture factor of `pattern` (a constant where this is inlined; `p` its index) into
/// the lanes of that pattern: every lane computes it, and a select keeps it (a store
/// under a branch would keep the loop from vectorising).
#[inline(always)]
fn floor_texture_lanes(s: &mut Scratch, m: usize, pattern: FloorPattern, p: u8) {
    let (x, y, floor, tex) = (&s.x[..m], &s.y[..m], &s.floor[..m], &mut s.tex[..m]);
    for i in 0..m {
        let t = floor_texture_by(floor_int_lanes, pattern, x[i], y[i]);
        tex[i] = if pattern_of(floor[i]) == p { t } else { tex[i] };
    }
}

/// `f32::clamp(x, lo, hi)` for `lo ≤ hi` (the camera's depth range; checked once per row
/// in [`PlaneRows::draw`]), without `clamp`'s check inside the loop: the same value,
/// NaN kept.
#[inline(always)]
fn clamp(x: f32, lo: f32, hi: f32) -> f32 {
    if x < lo {
        lo
    } else if x > hi {
        hi
    } else {
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(8))]
        // Rows of 640 plane columns, each column's ray at a random angle (as a camera's
        // are: n = √(1 + l²)), looking down or up at a random slope from anywhere in or
        // around the house, 200 rows a case (10⁶ pixels in all): each stretch's pixels are
        // the pixels drawn one by one, byte for byte. (An operation's order changed in a
        // product of the brightness shows in its f32 once in ~10⁹ pixels, out of a test's
        // reach: that the expressions are the same is the code's, by reading.)
        #[test]
        fn plane_stretches_shade_every_pixel_as_one_pixel_at_a_time(seed in 0u64..40, state in 1u64..u64::MAX) {
            let scene = Scene::generate(seed);
            let mut state = state;
            let mut next = move || {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                (state >> 11) as f64 / (1u64 << 53) as f64
            };
            let w = 640;
            for _ in 0..200 {
                let yaw = (next() - 0.5) * 7.0;
                let (s, c) = (yaw.sin(), yaw.cos());
                let dirs: Vec<(f64, f64, f64)> = (0..w)
                    .map(|_| {
                        let l = (next() - 0.5) * 2.4;
                        let n = (1.0 + l * l).sqrt();
                        ((c - s * l) / n, (s + c * l) / n, n)
                    })
                    .collect();
                let inv_n: Vec<f64> = dirs.iter().map(|d| 1.0 / d.2).collect();
                let wv = (next() - 0.5) * 2.0;
                let view = RowView {
                    scene: &scene,
                    px: -1.0 + next() * (scene.house.width + 2.0),
                    py: -1.0 + next() * (scene.house.height + 2.0),
                    ch: 0.2 + next() * 1.3,
                    wv,
                    inv_wv: 1.0 / wv,
                    lo: 0.5,
                    hi: 5.0,
                    inv_n: &inv_n,
                };
                let rays = Rays { dx: &dirs.iter().map(|d| d.0).collect::<Vec<_>>(), dy: &dirs.iter().map(|d| d.1).collect::<Vec<_>>(), n: &dirs.iter().map(|d| d.2).collect::<Vec<_>>(), inv_n: &inv_n };
                let (mut rgb, mut depth, mut sem) = (vec![0u8; 3 * w], vec![0f32; w], vec![0u32; w]);
                one_by_one(&view, rays, Out { rgb: &mut rgb, depth: &mut depth, sem: &mut sem });
                for isa in Isa::available().into_iter().filter(|&i| i != Isa::OneByOne) {
                    let mut planes = PlaneRows::with_isa(isa);
                    planes.start_frame(&dirs);
                    for u in 0..w {
                        planes.set(u, true);
                    }
                    let (mut rgb2, mut depth2, mut sem2) = (vec![0u8; 3 * w], vec![0f32; w], vec![0u32; w]);
                    planes.draw(&view, &mut rgb2, &mut depth2, &mut sem2);
                    for u in 0..w {
                        proptest::prop_assert_eq!(&rgb2[3 * u..3 * u + 3], &rgb[3 * u..3 * u + 3], "{:?}, column {}", isa, u);
                        proptest::prop_assert_eq!(depth2[u].to_bits(), depth[u].to_bits(), "{:?}, column {}", isa, u);
                        proptest::prop_assert_eq!(sem2[u], sem[u], "{:?}, column {}", isa, u);
                    }
                }
            }
        }

        // A row's stretches are its runs of set bits, wherever they start and end (word
        // edges included), and nothing else.
        #[test]
        fn the_stretches_are_the_runs_of_plane_columns(on in proptest::collection::vec(proptest::bool::ANY, 1..300)) {
            let w = on.len();
            let mut planes = PlaneRows::with_isa(Isa::OneByOne);
            planes.start_frame(&vec![(1.0, 0.0, 1.0); w]);
            for (u, &b) in on.iter().enumerate() {
                planes.set(u, b);
            }
            let mut found = vec![false; w];
            let mut u = 0;
            while let Some((a, b)) = next_stretch(&planes.bits, u) {
                proptest::prop_assert!(a < b && b <= w && a >= u);
                proptest::prop_assert!(b == w || !on[b], "a stretch ends before a plane column");
                found[a..b].iter_mut().for_each(|f| *f = true);
                u = b;
            }
            proptest::prop_assert_eq!(found, on);
        }
    }
}
