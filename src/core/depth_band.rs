//! Which depth pixels of a frame can mark obstacles (the pixel pass of paper §II-A's
//! obstacle map).
//!
//! A pixel marks an obstacle when its point's height lies in the obstacle band. On image
//! row v a point at z-depth d has height `camera_height + a·d` with `a = (cy − v − ½)/f`,
//! so the band is a depth interval per row; holes (0) and points at the far limit never
//! count. Down one column, a pixel at the depth of the column's previous in-band pixel
//! projects to the same ground point (the ground position depends on column and depth
//! only: vertical surfaces give one z-depth down a whole column), so it is dropped.
//!
//! Promise: [`BandPixels::compute`] is a pure function of the depth image and the
//! [`BandSpec`] — no pose, no map — and lists the pixels in the order the obstacle map
//! projects them (row by row, left to right). So it may run ahead of the agent on another
//! thread (a replay's read-ahead does), and the map update is the same either way.

use crate::oracle::frame::Frame;

/// Everything the pass depends on besides the depth pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BandSpec {
    pub width: usize,
    pub height: usize,
    pub focal: f64,
    pub cy: f64,
    pub camera_height: f64,
    pub max_depth: f32,
    pub min_height: f64,
    pub max_height: f64,
}

/// The pass's result: the pixels `(column, depth)` to project, and per column the nearest
/// in-band depth (the maximum depth where none is).
#[derive(Debug, Clone, Default)]
pub struct BandPixels {
    spec: Option<BandSpec>,
    pixels: Vec<(u32, f32)>,
    col_range: Vec<f32>,
    /// Per column, the depth of its last in-band pixel so far (scratch).
    col_last: Vec<f32>,
}

/// Runs the band pass over `frame`'s depth ahead of the agent (a replay's read-ahead
/// thread does, so the agent's thread need not); the obstacle map uses it when its own
/// spec is `spec`.
pub fn prepare(frame: &Frame, spec: BandSpec) {
    frame.prepare_ahead(|f| {
        let mut b = BandPixels::default();
        b.compute(&f.depth, spec);
        b.shrink();
        b
    });
}

impl BandPixels {
    /// The spec this was computed for (None before the first computation).
    pub fn spec(&self) -> Option<BandSpec> {
        self.spec
    }
    pub fn pixels(&self) -> &[(u32, f32)] {
        &self.pixels
    }
    pub fn col_range(&self) -> &[f32] {
        &self.col_range
    }

    /// Gives back the room a one-off computation does not need (its scratch, the unused
    /// pixel capacity): for results kept beside a frame.
    pub fn shrink(&mut self) {
        self.pixels.shrink_to_fit();
        self.col_last = Vec::new();
    }

    /// Recomputes for `depth` (row-major, `spec.width × spec.height`), reusing the buffers.
    ///
    /// On a CPU with AVX2 the same code is compiled a second time for it, and that copy
    /// runs: the band test compares 8 depths per instruction instead of 4 (the mapping
    /// bench's obstacle stage 0.121 → 0.110 ms per 640×480 frame). The result cannot differ:
    /// the pass only compares, takes minima and copies, and Rust gives each of those one
    /// meaning whatever instructions carry it (no fused or reordered float arithmetic is
    /// ever introduced). Pinned: `the_pass_is_the_per_pixel_test` runs both copies, and CI
    /// replays the traces on an emulated CPU without AVX.
    pub fn compute(&mut self, depth: &[f32], spec: BandSpec) {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (detected just above), all `compute_avx2` needs.
            return unsafe { self.compute_avx2(depth, spec) };
        }
        self.compute_portable(depth, spec)
    }

    /// [`Self::compute`] compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn compute_avx2(&mut self, depth: &[f32], spec: BandSpec) {
        self.compute_portable(depth, spec)
    }

    /// [`Self::compute`] for any CPU; inlined into each caller, so each copy is compiled
    /// for its caller's instruction set.
    #[inline(always)]
    fn compute_portable(&mut self, depth: &[f32], spec: BandSpec) {
        let (w, h) = (spec.width, spec.height);
        let (f, cy, ch, max_d) = (spec.focal, spec.cy, spec.camera_height, spec.max_depth);
        self.spec = Some(spec);
        self.pixels.clear();
        // Room for every pixel once, so a buffer kept across frames never grows (the
        // obstacle map's hot path allocates nothing per frame).
        self.pixels.reserve(w * h);
        self.col_range.clear();
        self.col_range.resize(w, max_d);
        self.col_last.clear();
        self.col_last.resize(w, -1.0);
        let (hmin, hmax) = (spec.min_height, spec.max_height);
        let far = max_d - 1e-3;
        for v in 0..h.min(depth.len() / w.max(1)) {
            // Height of a point at depth d on this row: z = ch + a·d.
            let a = (cy - (v as f64 + 0.5)) / f;
            // Depth interval of this row whose points fall in the obstacle band.
            let (dlo, dhi) = if a > 1e-12 {
                ((hmin - ch) / a, (hmax - ch) / a)
            } else if a < -1e-12 {
                ((hmax - ch) / a, (hmin - ch) / a)
            } else if ch >= hmin && ch <= hmax {
                (0.0, f64::INFINITY)
            } else {
                continue;
            };
            let (dlo, dhi) = (dlo.max(0.0) as f32, dhi.min(far as f64) as f32);
            // No depth can pass `d >= dlo && d <= dhi && d > 0` when the interval is
            // empty or ends at 0: the rows above the horizon when the band's top is the
            // camera's height (the default band, and VLFM's), half the frame.
            if dlo > dhi || dhi <= 0.0 {
                continue;
            }
            // `d >= dlo && d > 0` in one comparison: with dlo > 0 the first implies the
            // second, and with dlo = 0 both say d ≥ the least positive f32.
            let lo = if dlo > 0.0 { dlo } else { f32::from_bits(1) };
            let row = &depth[v * w..(v + 1) * w];
            // The band test and the repeat test, branch-free, 32 pixels at a time into a
            // bit mask (whether a pixel is in the band is unpredictable near obstacle
            // edges, and most in-band pixels repeat their column's depth); then only the
            // pixels left are visited, in column order. A row holds each column once, so
            // comparing with the columns' depths before the row is what testing one pixel
            // after another does. A hole (0) is "far": it never makes an obstacle.
            for chunk_i in 0..w.div_ceil(32) {
                let cols = chunk_i * 32..(chunk_i * 32 + 32).min(w);
                let (chunk, last) = (&row[cols.clone()], &self.col_last[cols]);
                let mut mask = match (<&[f32; 32]>::try_from(chunk), <&[f32; 32]>::try_from(last)) {
                    // A whole chunk: a loop of known length, which the compiler turns
                    // into vector compares and mask moves.
                    (Ok(chunk), Ok(last)) => band_mask(chunk.as_slice(), last.as_slice(), lo, dhi),
                    _ => band_mask(chunk, last, lo, dhi),
                };
                while mask != 0 {
                    let u = chunk_i * 32 + mask.trailing_zeros() as usize;
                    mask &= mask - 1;
                    let d = row[u];
                    self.col_last[u] = d;
                    self.col_range[u] = self.col_range[u].min(d);
                    self.pixels.push((u as u32, d));
                }
            }
        }
    }
}

/// Bit b set when `chunk[b]` (at most 32 pixels) lies in `[lo, dhi]` (NaN never does) and
/// differs from `last[b]`, its column's last in-band depth. Inlined, so a whole chunk's loop
/// has a known length.
#[inline(always)]
fn band_mask(chunk: &[f32], last: &[f32], lo: f32, dhi: f32) -> u32 {
    let mut mask = 0u32;
    for (b, (&d, &l)) in chunk.iter().zip(last).enumerate() {
        mask |= (((d >= lo) & (d <= dhi) & (d != l)) as u32) << b;
    }
    mask
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The pass as first written: every row, every pixel tested on its own.
    fn reference(depth: &[f32], spec: BandSpec) -> (Vec<(u32, f32)>, Vec<f32>) {
        let (w, h) = (spec.width, spec.height);
        let mut pixels = Vec::new();
        let mut col_range = vec![spec.max_depth; w];
        let mut col_last = vec![-1.0f32; w];
        let far = spec.max_depth - 1e-3;
        for v in 0..h.min(depth.len() / w.max(1)) {
            let a = (spec.cy - (v as f64 + 0.5)) / spec.focal;
            let ch = spec.camera_height;
            let (dlo, dhi) = if a > 1e-12 {
                ((spec.min_height - ch) / a, (spec.max_height - ch) / a)
            } else if a < -1e-12 {
                ((spec.max_height - ch) / a, (spec.min_height - ch) / a)
            } else if ch >= spec.min_height && ch <= spec.max_height {
                (0.0, f64::INFINITY)
            } else {
                continue;
            };
            let (dlo, dhi) = (dlo.max(0.0) as f32, dhi.min(far as f64) as f32);
            for u in 0..w {
                let d = depth[v * w + u];
                if d >= dlo && d <= dhi && d > 0.0 && d != col_last[u] {
                    col_last[u] = d;
                    col_range[u] = col_range[u].min(d);
                    pixels.push((u as u32, d));
                }
            }
        }
        (pixels, col_range)
    }

    proptest! {
        // Skipping the rows whose band ends at 0 and testing whole chunks of 32 at once
        // list the same pixels and ranges, bit for bit, as testing every pixel.
        #[test]
        fn the_pass_is_the_per_pixel_test(
            w in 1usize..100, h in 1usize..24,
            depth in proptest::collection::vec(prop_oneof![Just(0.0f32), Just(-0.0f32), Just(f32::from_bits(1)), Just(5.0f32), Just(5.0f32 - 1e-3), Just(f32::NAN), 0.1f32..5.0, Just(1.5f32)], 100 * 24),
            band in prop_oneof![Just((0.15, 0.88, 0.88)), Just((0.61, 0.88, 0.88)), (0.0f64..1.5, 0.0f64..1.5, 0.0f64..1.5)],
            focal in 2.0f64..200.0, cy_frac in 0.0f64..1.0,
        ) {
            let (min_height, max_height, camera_height) = band;
            let spec = BandSpec { width: w, height: h, focal, cy: cy_frac * h as f64, camera_height, max_depth: 5.0, min_height, max_height };
            let depth = &depth[..w * h];
            let (pixels, col_range) = reference(depth, spec);
            let bits = |p: &[(u32, f32)]| p.iter().map(|&(u, d)| (u, d.to_bits())).collect::<Vec<_>>();
            // The copy this CPU runs, and the portable one (what a CPU without AVX2 runs).
            let mut b = BandPixels::default();
            b.compute(depth, spec);
            let mut p = BandPixels::default();
            p.compute_portable(depth, spec);
            for b in [&b, &p] {
                prop_assert_eq!(bits(b.pixels()), bits(&pixels));
                prop_assert_eq!(b.col_range().iter().map(|d| d.to_bits()).collect::<Vec<_>>(), col_range.iter().map(|d| d.to_bits()).collect::<Vec<_>>());
            }
        }
    }

    fn spec() -> BandSpec {
        BandSpec { width: 4, height: 2, focal: 2.0, cy: 1.0, camera_height: 0.88, max_depth: 5.0, min_height: 0.15, max_height: 0.88 }
    }

    #[test]
    fn rows_keep_their_band_and_columns_drop_repeats() {
        // Row 0 looks up (a > 0): every point is above the camera, out of the band. Row 1
        // looks down (a = −0.25): heights 0.88 − d/4 lie in [0.15, 0.88] for d ≤ 2.92.
        let depth = [1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 3.5, 2.0];
        let mut b = BandPixels::default();
        b.compute(&depth, spec());
        assert_eq!(b.pixels(), &[(0, 1.0), (3, 2.0)]);
        assert_eq!(b.col_range(), &[1.0, 5.0, 5.0, 2.0]);
        // Three rows looking down with a wide band (every depth up to the far limit): a
        // depth its column had on the row above is dropped, a new one is kept.
        let s = BandSpec { height: 3, cy: 0.0, camera_height: 3.0, max_height: 3.0, ..spec() };
        let depth = [1.0, 0.0, 3.5, 2.0, 1.0, 0.0, 3.5, 2.0, 1.5, 0.0, 3.5, 2.0];
        b.compute(&depth, s);
        assert_eq!(b.spec(), Some(s));
        assert_eq!(b.pixels(), &[(0, 1.0), (2, 3.5), (3, 2.0), (0, 1.5)]);
        assert_eq!(b.col_range(), &[1.0, 5.0, 3.5, 2.0]);
    }

    #[test]
    fn short_depth_never_panics() {
        let mut b = BandPixels::default();
        b.compute(&[1.0, 2.0], spec());
        b.compute(&[], BandSpec { width: 0, ..spec() });
        assert!(b.pixels().is_empty());
    }
}
