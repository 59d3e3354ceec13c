//! Map geometry shared by every map layer: a square grid centred on the episode start.
//!
//! Cell (i, j) covers x ∈ [(i − N/2)·s, (i − N/2 + 1)·s), y likewise, in the odometry frame
//! (x forward at the start, y left). Index = j·N + i. The default (1000 cells at 5 cm,
//! 50 m × 50 m) is VLFM's map.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MapGeometry {
    pub size: usize,
    pub cell_m: f64,
}

impl Default for MapGeometry {
    fn default() -> Self {
        MapGeometry { size: 1000, cell_m: 0.05 }
    }
}

impl MapGeometry {
    #[inline]
    pub fn cells(&self) -> usize {
        self.size * self.size
    }
    #[inline]
    pub fn half(&self) -> f64 {
        self.size as f64 / 2.0
    }
    /// Cell coordinates of a point, or None outside the map. (Truncation of a value
    /// checked non-negative is floor, exactly; no libm call on this hot path.)
    #[inline]
    pub fn cell_ij(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let fi = x / self.cell_m + self.half();
        let fj = y / self.cell_m + self.half();
        if !(fi >= 0.0 && fj >= 0.0 && fi < self.size as f64 && fj < self.size as f64) {
            return None;
        }
        Some((fi as usize, fj as usize))
    }
    #[inline]
    pub fn cell(&self, x: f64, y: f64) -> Option<usize> {
        self.cell_ij(x, y).map(|(i, j)| j * self.size + i)
    }
    /// [`Self::cell`], bit for bit, with a multiplication by `inv` = 1 / `cell_m` instead of
    /// the two divisions, for loops over many points. The product differs from the
    /// quotient by a few ulps (under 1e-11 cells on maps up to 10⁶ cells wide), so it has
    /// the same floor unless it lies within 1e-9 of a cell boundary; there, and for
    /// non-finite input, the division decides.
    #[inline]
    pub fn cell_mul(&self, inv: f64, x: f64, y: f64) -> Option<usize> {
        self.cell_ij_mul(inv, x, y).map(|(i, j)| j * self.size + i)
    }
    /// [`Self::cell_ij`], bit for bit, the way [`Self::cell_mul`] computes it.
    #[inline]
    pub fn cell_ij_mul(&self, inv: f64, x: f64, y: f64) -> Option<(usize, usize)> {
        const EPS: f64 = 1e-9;
        let fi = x * inv + self.half();
        let fj = y * inv + self.half();
        let (ti, tj) = (fi as i64, fj as i64);
        let (ri, rj) = (fi - ti as f64, fj - tj as f64);
        if !(ri > EPS && ri < 1.0 - EPS && rj > EPS && rj < 1.0 - EPS) {
            return self.cell_ij(x, y);
        }
        let n = self.size as i64;
        (ti >= 0 && tj >= 0 && ti < n && tj < n && fi > 0.0 && fj > 0.0).then_some((ti as usize, tj as usize))
    }
    #[inline]
    pub fn center_ij(&self, i: usize, j: usize) -> (f64, f64) {
        (self.center_coord(i), self.center_coord(j))
    }
    /// The centre of column `i` in x, or of row `i` in y (the map is square and centred):
    /// [`Self::center_ij`]'s coordinates one at a time, so a loop over a rectangle can take
    /// each column's once.
    #[inline]
    pub fn center_coord(&self, i: usize) -> f64 {
        (i as f64 - self.half() + 0.5) * self.cell_m
    }
    #[inline]
    pub fn center(&self, idx: usize) -> (f64, f64) {
        self.center_ij(idx % self.size, idx / self.size)
    }
    /// The cell rectangle covering a disc, clipped to the map.
    pub fn rect_around(&self, x: f64, y: f64, r: f64) -> CellRect {
        let s = self.size as i64;
        let f = |v: f64| crate::math::floor(v / self.cell_m + self.half()) as i64;
        CellRect {
            i0: f(x - r).clamp(0, s - 1) as usize,
            j0: f(y - r).clamp(0, s - 1) as usize,
            i1: f(x + r).clamp(0, s - 1) as usize,
            j1: f(y + r).clamp(0, s - 1) as usize,
        }
    }
}

/// The name of the first check that fails (tests: which part of a map's state differs
/// from another's).
#[cfg(test)]
pub(crate) fn first_failed<const N: usize>(checks: [(&'static str, bool); N]) -> Option<&'static str> {
    checks.into_iter().find(|(_, same)| !same).map(|(what, _)| what)
}

/// An inclusive rectangle of cells.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CellRect {
    pub i0: usize,
    pub j0: usize,
    pub i1: usize,
    pub j1: usize,
}

impl CellRect {
    /// Sets every cell of the rectangle in a row-major layer `size` cells wide to `v`: a
    /// map cleared where it was written, not over its whole 10⁶ cells.
    pub fn fill<T: Copy>(&self, layer: &mut [T], size: usize, v: T) {
        for j in self.j0..=self.j1 {
            layer[j * size + self.i0..=j * size + self.i1].fill(v);
        }
    }
    pub fn union(&self, o: &CellRect) -> CellRect {
        CellRect { i0: self.i0.min(o.i0), j0: self.j0.min(o.j0), i1: self.i1.max(o.i1), j1: self.j1.max(o.j1) }
    }
    pub fn grow(&self, m: usize, size: usize) -> CellRect {
        CellRect {
            i0: self.i0.saturating_sub(m),
            j0: self.j0.saturating_sub(m),
            i1: (self.i1 + m).min(size - 1),
            j1: (self.j1 + m).min(size - 1),
        }
    }
    pub fn contains(&self, i: usize, j: usize) -> bool {
        i >= self.i0 && i <= self.i1 && j >= self.j0 && j <= self.j1
    }
}

/// Everything the maps changed during one step, in a canonical byte form, for the state
/// hash (docs/ARCHITECTURE.md, "Determinism"). Hashing the change rather than the whole map keeps the hash chain
/// O(cells touched) per step; by induction over the chain each link still commits to the
/// complete map state, since every map starts empty.
#[derive(Debug, Default, Clone)]
pub struct ChangeLog {
    pub bytes: Vec<u8>,
}

impl ChangeLog {
    pub const OBSTACLE: u8 = 1;
    pub const EXPLORED: u8 = 2;
    pub const VALUE: u8 = 3;
    /// A cell's change: its tag and index (little-endian u32), 5 bytes.
    #[inline]
    pub fn cell(&mut self, tag: u8, idx: usize) {
        let i = (idx as u32).to_le_bytes();
        self.bytes.extend_from_slice(&[tag, i[0], i[1], i[2], i[3]]);
    }
    /// A value-map cell's fusion: [`Self::VALUE`], the index, the value's and the
    /// confidence's bits (little-endian), 13 bytes — written as one slice, so a projection
    /// fusing thousands of cells pays one capacity check per cell, not four.
    #[inline]
    pub fn value(&mut self, idx: usize, v: f32, c: f32) {
        let (i, v, c) = ((idx as u32).to_le_bytes(), v.to_bits().to_le_bytes(), c.to_bits().to_le_bytes());
        self.bytes.extend_from_slice(&[Self::VALUE, i[0], i[1], i[2], i[3], v[0], v[1], v[2], v[3], c[0], c[1], c[2], c[3]]);
    }
    pub fn clear(&mut self) {
        self.bytes.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        // `cell_mul` is `cell`, exactly: on random points, on points a few ulps from cell
        // boundaries (where the product and the quotient may floor differently), and off
        // the map.
        #[test]
        fn cell_mul_equals_cell(x in -40.0f64..40.0, y in -40.0f64..40.0, k in -800i64..800, ulps in -4i64..4, size in prop::sample::select(vec![100usize, 1000, 1001, 4000])) {
            for cell_m in [0.05, 0.1, 0.025, 0.07] {
                let g = MapGeometry { size, cell_m };
                let inv = 1.0 / cell_m;
                prop_assert_eq!(g.cell_mul(inv, x, y), g.cell(x, y));
                // A boundary k·cell_m nudged by a few ulps.
                let b = f64::from_bits(((k as f64 * cell_m).to_bits() as i64 + ulps) as u64);
                prop_assert_eq!(g.cell_mul(inv, b, y), g.cell(b, y));
                prop_assert_eq!(g.cell_mul(inv, x, b), g.cell(x, b));
            }
        }
    }

    #[test]
    fn a_change_is_its_tag_then_little_endian_index_value_and_confidence() {
        let mut log = ChangeLog::default();
        log.cell(ChangeLog::OBSTACLE, 0x0403_0201);
        log.value(0x0807_0605, f32::from_bits(0x0c0b_0a09), f32::from_bits(0x100f_0e0d));
        let want: Vec<u8> = [vec![ChangeLog::OBSTACLE, 1, 2, 3, 4], vec![ChangeLog::VALUE], (5..=16).collect()].concat();
        assert_eq!(log.bytes, want);
    }

    #[test]
    fn cell_mul_off_the_map_and_non_finite() {
        let g = MapGeometry::default();
        for (x, y) in [(25.0, 0.0), (-25.0, 0.0), (-25.000001, 0.0), (24.99999, 0.0), (f64::NAN, 0.0), (f64::INFINITY, 1.0), (0.0, -1e300)]
        {
            assert_eq!(g.cell_mul(20.0, x, y), g.cell(x, y), "({x}, {y})");
        }
    }
}
