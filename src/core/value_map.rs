//! The semantic value map (paper §II-B, Eq. 1–3).
//!
//! Each VLM reply gives four direction scores. `go forward` is projected onto the cells of
//! the current view cone (clipped by obstacles, from depth — see
//! [`crate::core::obstacle_map`]); `go backward`, `turn left` and `turn right` onto
//! sectors centred at heading +180°, +90° and −90°, of configurable radius and width. Each
//! projected cell gets the confidence of Eq. (1),
//! `c(d, θ) = exp(−λ d) · cos²(θ / (θ_fov/2) · π/2)`, with θ measured from the axis of the
//! cone or sector and θ_fov its width, and is fused with what the cell held by Eq. (2)–(3).
//! Fusion touches only the cells just projected — never the whole map.
//!
//! All arithmetic is f32 with `libm` transcendental functions, so values are bit-identical
//! across machines.

use crate::core::grid::{CellRect, ChangeLog, MapGeometry};
use crate::core::obstacle_map::Cone;
use crate::math::{atan2_ahead, cos, sin, wrap_angle, PI};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ValueMapConfig {
    /// λ of Eq. (1), per metre.
    pub lambda: f32,
    /// Radius of the backward / left / right sectors, metres.
    pub sector_radius_m: f64,
    /// Full angular width of those sectors, degrees (θ_fov of Eq. (1) for them).
    pub sector_width_deg: f64,
    /// Frontier value = mean value of observed cells within this radius of its midpoint.
    pub frontier_radius_m: f64,
}

impl Default for ValueMapConfig {
    fn default() -> Self {
        ValueMapConfig { lambda: 0.2, sector_radius_m: 2.5, sector_width_deg: 90.0, frontier_radius_m: 0.5 }
    }
}

/// The cells to visit for a sector (apex `(x, y)`, radius `r`, axis angle `axis`, half
/// width `half`): the bounding box of the apex, the arc's ends and the arc's extreme points
/// in x and y, grown by one cell, within the disc's box. Every cell centre inside the
/// sector lies in it, and it is visited in the same row-major order as the disc's box, so
/// the fused cells and their order are the same — the projection just skips the cells it
/// would reject (three quarters of them for a 90° sector).
fn sector_rect(geo: MapGeometry, x: f64, y: f64, r: f64, axis: f64, half: f64) -> CellRect {
    let disc = geo.rect_around(x, y, r);
    let (mut x0, mut y0, mut x1, mut y1) = (x, y, x, y);
    let mut take = |a: f64| {
        let (px, py) = (x + r * cos(a), y + r * sin(a));
        x0 = x0.min(px);
        y0 = y0.min(py);
        x1 = x1.max(px);
        y1 = y1.max(py);
    };
    take(axis - half);
    take(axis + half);
    for k in 0..4 {
        let a = k as f64 * PI / 2.0;
        if wrap_angle(a - axis).abs() <= half + 1e-9 {
            take(a);
        }
    }
    let m = geo.cell_m;
    let lo = geo.rect_around(x0 - m, y0 - m, 0.0);
    let hi = geo.rect_around(x1 + m, y1 + m, 0.0);
    CellRect { i0: lo.i0.max(disc.i0), j0: lo.j0.max(disc.j0), i1: hi.i1.min(disc.i1), j1: hi.j1.min(disc.j1) }
}

/// Eq. (1): confidence of a point at distance `d` (m) and angle `theta` (rad) from the
/// axis of a view of full width `fov` (rad). Zero outside the view.
#[inline]
pub fn confidence(d: f32, theta: f32, fov: f32, lambda: f32) -> f32 {
    match angular(theta, fov) {
        Some(a) => distance_weighted(d, a, lambda),
        None => 0.0,
    }
}

/// The angle's factor in Eq. (1), cos(θ / (θ_fov/2) · π/2), before it is squared; None
/// outside the view (|θ| > θ_fov/2).
#[inline]
fn angular(theta: f32, fov: f32) -> Option<f32> {
    let half = fov * 0.5;
    if theta.abs() > half {
        return None;
    }
    Some(crate::math::cosf(theta / half * std::f32::consts::FRAC_PI_2))
}

/// Eq. (1) inside the view, from the angle's factor `a` ([`angular`]).
#[inline]
fn distance_weighted(d: f32, a: f32, lambda: f32) -> f32 {
    crate::math::expf(-lambda * d) * a * a
}

/// VLFM's confidence (Yokoyama et al., ICRA 2024, and its code) for the `vlfm` baseline: highest
/// on the optical axis and falling to a floor at the edge of the view,
/// `0.25 + 0.75 · cos²(θ / (θ_fov/2) · π/2)`, with no distance term. Zero outside the view.
#[inline]
pub fn vlfm_confidence(theta: f32, fov: f32) -> f32 {
    vlfm_of(angular(theta, fov))
}

/// VLFM's confidence from Eq. (1)'s angular factor ([`angular`]; None outside the view).
#[inline]
fn vlfm_of(a: Option<f32>) -> f32 {
    match a {
        Some(a) => 0.25 + 0.75 * a * a,
        None => 0.0,
    }
}

/// VLFM's `_decision_threshold` (vlfm/mapping/value_map.py, `ValueMap`): a new confidence
/// under it does not lower a more confident cell.
pub const VLFM_DECISION_THRESHOLD: f32 = 0.35;

/// The radius VLFM reads the value map in around each frontier
/// (`ITMPolicyV2._sort_frontiers_by_value` in vlfm/policy/itm_policy.py:
/// `self._value_map.sort_waypoints(frontiers, 0.5)`).
pub const VLFM_WAYPOINT_RADIUS_M: f64 = 0.5;

/// Eq. (2)–(3): confidence-weighted fusion of a new observation into a cell.
/// Returns the previous state unchanged (bit for bit) when the new confidence is zero.
#[inline]
pub fn fuse(v_prev: f32, c_prev: f32, v_curr: f32, c_curr: f32) -> (f32, f32) {
    // No new confidence: Eq. (2)–(3) return the previous state; return it exactly rather
    // than through a rounding division.
    if c_curr <= 0.0 {
        return (v_prev, c_prev);
    }
    let s = c_curr + c_prev;
    ((c_curr * v_curr + c_prev * v_prev) / s, (c_curr * c_curr + c_prev * c_prev) / s)
}

/// Which direction a score belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Direction {
    Forward,
    Backward,
    Left,
    Right,
}

pub struct ValueMap {
    pub geo: MapGeometry,
    pub cfg: ValueMapConfig,
    value: Vec<f32>,
    conf: Vec<f32>,
    /// The least and greatest index fused so far (`(usize::MAX, 0)` before the first):
    /// every cell written lies between them (what [`ValueMap::clear`] clears).
    written: (usize, usize),
    /// Per image column of the cone being projected, Eq. (1)'s angular factor
    /// ([`ValueMap::angular_by_column`]; scratch, kept so a step allocates nothing).
    col_angular: Vec<Option<f32>>,
    /// Per column of the sector being projected, the products of its offset from the apex
    /// ([`ValueMap::project_sector_over`]; scratch).
    sector_cols: Vec<[f64; 3]>,
    /// The distance terms of the last apex's cells ([`DistanceMemo`]).
    memo: DistanceMemo,
}

/// Eq. (1)'s distance term `exp(−λ d)` of the cells around one apex, kept while the apex
/// stays: the agent turns in place on many steps, and a turn moves its sectors but not
/// their cells' distances, so their `expf` is taken once. A cell's term is a pure function
/// of the apex's coordinates, the cell, the map's geometry, the radius and λ (the memo's
/// key): memoising it changes no bit.
#[derive(Debug)]
struct DistanceMemo {
    /// The apex's x and y, the map's size and cell, the radius and λ, as bits (`None`
    /// before the first apex).
    key: Option<[u64; 6]>,
    /// The disc's box around the apex: the cells the memo holds, row-major.
    rect: CellRect,
    /// Per cell: the stamp of the apex it was taken for, and the term.
    cells: Vec<(u32, f32)>,
    /// The current apex's stamp; a cell holds a term for this apex when its stamp is this.
    stamp: u32,
}

impl Default for DistanceMemo {
    fn default() -> Self {
        DistanceMemo { key: None, rect: CellRect { i0: 0, j0: 0, i1: 0, j1: 0 }, cells: Vec::new(), stamp: 0 }
    }
}

impl DistanceMemo {
    /// Makes the memo the one for the apex `(x, y)`, radius `r` and λ `lambda`: kept when
    /// that is the memo's key, else every cell forgotten (by a new stamp, not a clearing).
    fn aim(&mut self, geo: MapGeometry, x: f64, y: f64, r: f64, lambda: f32) {
        let key = [x.to_bits(), y.to_bits(), geo.size as u64, geo.cell_m.to_bits(), r.to_bits(), lambda.to_bits() as u64];
        if self.key == Some(key) {
            return;
        }
        self.key = Some(key);
        self.rect = geo.rect_around(x, y, r);
        let n = (self.rect.i1 - self.rect.i0 + 1) * (self.rect.j1 - self.rect.j0 + 1);
        if self.cells.len() < n {
            self.cells.resize(n, (0, 0.0));
        }
        if self.stamp == u32::MAX {
            // Every stamp used: forget them all (once in four billion apexes).
            self.cells.fill((0, 0.0));
            self.stamp = 0;
        }
        self.stamp += 1;
    }

    /// Whether the memo holds every cell of `rect`.
    fn holds(&self, rect: CellRect) -> bool {
        let r = self.rect;
        self.key.is_some() && rect.i0 >= r.i0 && rect.i1 <= r.i1 && rect.j0 >= r.j0 && rect.j1 <= r.j1
    }

    /// Cell (i, j)'s term, `term()` taken when the memo does not hold it yet; (i, j) is a
    /// cell the memo holds ([`Self::holds`]).
    #[inline]
    fn weight(&mut self, i: usize, j: usize, term: impl FnOnce() -> f32) -> f32 {
        let r = self.rect;
        let slot = &mut self.cells[(j - r.j0) * (r.i1 - r.i0 + 1) + (i - r.i0)];
        if slot.0 != self.stamp {
            *slot = (self.stamp, term());
        }
        slot.1
    }
}

impl ValueMap {
    pub fn new(geo: MapGeometry, cfg: ValueMapConfig) -> Self {
        ValueMap {
            geo,
            cfg,
            value: vec![0.0; geo.cells()],
            conf: vec![0.0; geo.cells()],
            written: (usize::MAX, 0),
            col_angular: Vec::new(),
            sector_cols: Vec::new(),
            memo: DistanceMemo::default(),
        }
    }

    /// Back to the map [`ValueMap::new`] makes, its layers kept: zeroed between the least
    /// and greatest index ever fused — the rows the episode's views swept, not the 8 MB of
    /// a fresh map's zeroed layers (test `a_cleared_map_is_a_new_one` in the agent).
    pub fn clear(&mut self) {
        let (lo, hi) = std::mem::replace(&mut self.written, (usize::MAX, 0));
        if lo <= hi {
            self.value[lo..=hi].fill(0.0);
            self.conf[lo..=hi].fill(0.0);
        }
    }

    /// Which state differs from `o`'s, if any (tests: a cleared map against a new one).
    #[cfg(test)]
    pub(crate) fn differs_from(&self, o: &ValueMap) -> Option<&'static str> {
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        crate::core::grid::first_failed([
            ("value", bits(&self.value) == bits(&o.value)),
            ("conf", bits(&self.conf) == bits(&o.conf)),
            ("written", self.written == o.written),
        ])
    }

    #[inline]
    pub fn value(&self, idx: usize) -> f32 {
        self.value[idx]
    }
    #[inline]
    pub fn conf(&self, idx: usize) -> f32 {
        self.conf[idx]
    }

    #[inline]
    fn fuse_cell(&mut self, idx: usize, v: f32, c: f32, log: &mut ChangeLog) {
        if self.fuse_unrecorded(idx, v, c, log) {
            self.mark_written(idx, idx);
        }
    }

    /// [`Self::fuse_cell`] but for the written range, which the caller marks: whether the
    /// cell was fused (a zero confidence fuses nothing).
    #[inline]
    fn fuse_unrecorded(&mut self, idx: usize, v: f32, c: f32, log: &mut ChangeLog) -> bool {
        if c <= 0.0 {
            return false;
        }
        let (nv, nc) = fuse(self.value[idx], self.conf[idx], v, c);
        self.value[idx] = nv;
        self.conf[idx] = nc;
        log.value(idx, nv, nc);
        true
    }

    /// Widens the written range to hold `lo..=hi`.
    #[inline]
    fn mark_written(&mut self, lo: usize, hi: usize) {
        self.written = (self.written.0.min(lo), self.written.1.max(hi));
    }

    /// Projects the forward score onto the view cone's cells with Eq. (1)'s confidence: its
    /// angular factor once per image column (a cell's angle is its column's), the distance
    /// term per cell — the same operations as [`confidence`], so the same bits (pinned by
    /// `the_cone_projections_fuse_what_the_per_cell_confidence_fuses`).
    pub fn project_cone(&mut self, cone: &Cone, hfov_rad: f32, score: f32, log: &mut ChangeLog) {
        let lambda = self.cfg.lambda;
        let by_col = self.angular_by_column(cone, hfov_rad);
        for cell in &cone.cells {
            // Outside the view the confidence is 0, which fuses nothing.
            if let Some(a) = by_col[cell.col as usize] {
                self.fuse_cell(cell.idx as usize, score, distance_weighted(cell.dist, a, lambda), log);
            }
        }
        self.col_angular = by_col;
    }

    /// The `vlfm` baseline: one target-similarity score onto the view cone's cells, with
    /// VLFM's confidence ([`vlfm_confidence`]) and its fusion: a new confidence below
    /// [`VLFM_DECISION_THRESHOLD`] that is also below the cell's confidence so far is
    /// dropped (VLFM's `ValueMap._fuse_new_data`, vlfm/mapping/value_map.py: such pixels
    /// are "silenced into 0s"), the rest fused as Eq. (2)–(3).
    ///
    /// VLFM's confidence depends on the angle alone: its cosine is taken once per image
    /// column, as in [`Self::project_cone`].
    pub fn project_cone_vlfm(&mut self, cone: &Cone, hfov_rad: f32, score: f32, log: &mut ChangeLog) {
        let by_col = self.angular_by_column(cone, hfov_rad);
        for cell in &cone.cells {
            let idx = cell.idx as usize;
            let c = vlfm_of(by_col[cell.col as usize]);
            if c < VLFM_DECISION_THRESHOLD && c < self.conf[idx] {
                continue;
            }
            self.fuse_cell(idx, score, c, log);
        }
        self.col_angular = by_col;
    }

    /// Eq. (1)'s angular factor of each of the cone's image columns, in the kept scratch
    /// (taken out; the caller puts it back).
    fn angular_by_column(&mut self, cone: &Cone, hfov_rad: f32) -> Vec<Option<f32>> {
        let mut by_col = std::mem::take(&mut self.col_angular);
        by_col.clear();
        by_col.extend(cone.col_angle.iter().map(|&theta| angular(theta, hfov_rad)));
        by_col
    }

    /// The cone projection with another confidence rule, of the cell's angle and its
    /// confidence so far (for tests that compare or plant rules; the `vlfm` policy calls
    /// [`Self::project_cone_vlfm`]).
    pub fn project_cone_with(&mut self, cone: &Cone, score: f32, confidence: impl Fn(f32, f32) -> f32, log: &mut ChangeLog) {
        for cell in &cone.cells {
            let c = confidence(cone.angle(cell), self.conf[cell.idx as usize]);
            self.fuse_cell(cell.idx as usize, score, c, log);
        }
    }

    /// A frontier's value as VLFM ranks frontiers (`ValueMap.sort_waypoints(frontiers, 0.5)`
    /// in vlfm/mapping/value_map.py, reading `pixel_value_within_radius` of
    /// vlfm/utils/img_utils.py with its default reduction): the median of the non-zero
    /// values within `r` of (x, y), −1 when there is none. The median of an even count is
    /// the mean of the two middle values, as numpy's.
    pub fn vlfm_waypoint_value(&self, x: f64, y: f64, r: f64) -> f32 {
        let rect = self.geo.rect_around(x, y, r);
        let mut seen = Vec::new();
        for j in rect.j0..=rect.j1 {
            for i in rect.i0..=rect.i1 {
                let (cx, cy) = self.geo.center_ij(i, j);
                if (cx - x) * (cx - x) + (cy - y) * (cy - y) > r * r {
                    continue;
                }
                let v = self.value[j * self.geo.size + i];
                if v > 0.0 {
                    seen.push(v);
                }
            }
        }
        if seen.is_empty() {
            return -1.0;
        }
        // The middle one (or two) selected, not the whole list sorted.
        let n = seen.len();
        let (below, &mut upper, _) = seen.select_nth_unstable_by(n / 2, f32::total_cmp);
        if n % 2 == 1 {
            upper
        } else {
            let lower = below.iter().copied().max_by(f32::total_cmp).expect("n is even and positive");
            (lower + upper) / 2.0
        }
    }

    /// Projects a score onto the sector centred at `yaw + offset` around (x, y). The cells
    /// visited are the sector's box (`sector_rect`), not the disc's, and the angle is
    /// `atan2`'s taken the short way ([`atan2_ahead`]: every cell kept lies ahead of the apex
    /// along the axis); both pinned, log byte for byte, to the disc's box with `atan2` by
    /// `the_sector_projection_fuses_what_the_reference_loop_fuses`.
    pub fn project_sector(&mut self, x: f64, y: f64, yaw: f64, offset: f64, score: f32, log: &mut ChangeLog) {
        let half = crate::math::deg(self.cfg.sector_width_deg) / 2.0;
        let rect = sector_rect(self.geo, x, y, self.cfg.sector_radius_m, yaw + offset, half);
        self.project_sector_over(rect, x, y, yaw + offset, score, log);
    }

    /// The sector projection over the cells of `rect` (which must hold the sector): the
    /// loop of `Self::project_sector_reference` (tests only), with what depends on a cell's column
    /// alone (or its row alone) taken once per column (row), the angle by [`atan2_ahead`],
    /// and the distance term of Eq. (1) taken from the apex's memo ([`DistanceMemo`]) — the
    /// same operations on the same operands, so the same bits
    /// (`the_sector_projection_fuses_what_the_reference_loop_fuses`).
    #[inline]
    fn project_sector_over(&mut self, rect: CellRect, x: f64, y: f64, axis: f64, score: f32, log: &mut ChangeLog) {
        let r = self.cfg.sector_radius_m;
        let width = crate::math::deg(self.cfg.sector_width_deg);
        let half = width / 2.0;
        let cos_half = cos(half);
        let (ax, ay) = (cos(axis), sin(axis));
        let lambda = self.cfg.lambda;
        let geo = self.geo;
        let mut memo = std::mem::take(&mut self.memo);
        memo.aim(geo, x, y, r, lambda);
        // The sector's box lies in the disc's, which the memo holds (`sector_rect`); a box
        // that did not would take every term afresh.
        let memoised = memo.holds(rect);
        // The cells are visited in increasing index order, so the first and the last fused
        // are the least and the greatest: the written range is widened once (`lo > hi`:
        // none fused).
        let (mut lo, mut hi) = (usize::MAX, 0);
        // Per column: dx², dx·ax and (−dx)·ay, the products the reference takes per cell
        // (`dx * dx`, `dx * ax`, `-dx * ay`), each the same rounding.
        let mut cols = std::mem::take(&mut self.sector_cols);
        cols.clear();
        cols.extend((rect.i0..=rect.i1).map(|i| {
            let dx = geo.center_coord(i) - x;
            [dx * dx, dx * ax, -dx * ay]
        }));
        for j in rect.j0..=rect.j1 {
            let dy = geo.center_coord(j) - y;
            let (dyy, dya, dyx) = (dy * dy, dy * ay, dy * ax);
            let row = j * geo.size;
            for (k, &[dxx, dxa, ndxy]) in cols.iter().enumerate() {
                let i = rect.i0 + k;
                let d2 = dxx + dyy;
                if d2 > r * r || d2 < 1e-12 {
                    continue;
                }
                let d = d2.sqrt();
                let along = dxa + dya;
                // Cheap inside test first; the angle only for cells inside.
                if along < d * cos_half {
                    continue;
                }
                let across = ndxy + dyx;
                let theta = atan2_ahead(across, along);
                // Eq. (1) as `confidence` takes it: zero outside the view, else the
                // distance term (memoised per cell for this apex) times the angle's factor
                // squared, in that order.
                let c = match angular(theta as f32, width as f32) {
                    Some(a) => {
                        let term = || crate::math::expf(-lambda * d as f32);
                        (if memoised { memo.weight(i, j, term) } else { term() }) * a * a
                    }
                    None => 0.0,
                };
                if self.fuse_unrecorded(row + i, score, c, log) {
                    (lo, hi) = (lo.min(row + i), row + i);
                }
            }
        }
        if lo <= hi {
            self.mark_written(lo, hi);
        }
        self.sector_cols = cols;
        self.memo = memo;
    }

    /// The sector projection as it was written first: every cell of the disc's box, each
    /// cell's centre and products taken in the cell, the angle by `atan2`, the confidence
    /// by [`confidence`] (what [`Self::project_sector`] is pinned to).
    #[cfg(test)]
    fn project_sector_reference(&mut self, x: f64, y: f64, axis: f64, score: f32, log: &mut ChangeLog) {
        let rect = self.geo.rect_around(x, y, self.cfg.sector_radius_m);
        let r = self.cfg.sector_radius_m;
        let width = crate::math::deg(self.cfg.sector_width_deg);
        let half = width / 2.0;
        let cos_half = cos(half);
        let (ax, ay) = (cos(axis), sin(axis));
        let lambda = self.cfg.lambda;
        for j in rect.j0..=rect.j1 {
            for i in rect.i0..=rect.i1 {
                let (cx, cy) = self.geo.center_ij(i, j);
                let (dx, dy) = (cx - x, cy - y);
                let d2 = dx * dx + dy * dy;
                if d2 > r * r || d2 < 1e-12 {
                    continue;
                }
                let d = d2.sqrt();
                let along = dx * ax + dy * ay;
                if along < d * cos_half {
                    continue;
                }
                let across = -dx * ay + dy * ax;
                let theta = crate::math::atan2(across, along);
                let c = confidence(d as f32, theta as f32, width as f32, lambda);
                self.fuse_cell(j * self.geo.size + i, score, c, log);
            }
        }
    }

    /// Mean value of observed cells (confidence > 0) within the frontier radius of (x, y);
    /// 0 when none was observed.
    pub fn value_around(&self, x: f64, y: f64) -> f32 {
        self.mean_observed_within(x, y, self.cfg.frontier_radius_m)
    }

    /// The mean [`Self::value_around`] reads, within `r` of (x, y). Each column's squared
    /// offset `(cx − x)²` is taken once, not once per row: the same products, so the same
    /// sum (pinned to [`Self::mean_observed_within_reference`] by
    /// `the_mean_around_a_point_is_the_per_cell_loops`).
    fn mean_observed_within(&self, x: f64, y: f64, r: f64) -> f32 {
        let rect = self.geo.rect_around(x, y, r);
        let (mut sum, mut n) = (0.0f64, 0u32);
        let mut across = [0.0f64; 64];
        let cols = rect.i1 - rect.i0 + 1;
        if cols > across.len() {
            return self.mean_observed_within_reference(x, y, r);
        }
        for (k, a) in across[..cols].iter_mut().enumerate() {
            let dx = self.geo.center_coord(rect.i0 + k) - x;
            *a = dx * dx;
        }
        for j in rect.j0..=rect.j1 {
            let dy = self.geo.center_coord(j) - y;
            let dyy = dy * dy;
            let row = j * self.geo.size + rect.i0;
            for (k, &dxx) in across[..cols].iter().enumerate() {
                if dxx + dyy > r * r {
                    continue;
                }
                let idx = row + k;
                if self.conf[idx] > 0.0 {
                    sum += self.value[idx] as f64;
                    n += 1;
                }
            }
        }
        if n == 0 {
            0.0
        } else {
            (sum / n as f64) as f32
        }
    }

    /// [`Self::mean_observed_within`] as first written, each cell's centre and offsets
    /// taken in the cell (for radii wider than its column table, and what it is pinned to).
    fn mean_observed_within_reference(&self, x: f64, y: f64, r: f64) -> f32 {
        let rect = self.geo.rect_around(x, y, r);
        let (mut sum, mut n) = (0.0f64, 0u32);
        for j in rect.j0..=rect.j1 {
            for i in rect.i0..=rect.i1 {
                let (cx, cy) = self.geo.center_ij(i, j);
                if (cx - x) * (cx - x) + (cy - y) * (cy - y) > r * r {
                    continue;
                }
                let idx = j * self.geo.size + i;
                if self.conf[idx] > 0.0 {
                    sum += self.value[idx] as f64;
                    n += 1;
                }
            }
        }
        if n == 0 {
            0.0
        } else {
            (sum / n as f64) as f32
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::obstacle_map::ConeCell;
    use proptest::prelude::*;

    proptest! {
        // The projection fuses the cells, values and order of the reference loop over the
        // disc's box, bit for bit: several sectors in a row from one apex, then from apexes
        // moved a little or far (so cells fuse over earlier values), widths past 180°
        // (where the angle takes atan2's long way).
        #[test]
        fn the_sector_projection_fuses_what_the_reference_loop_fuses(
            start in (-3.0f64..3.0, -3.0f64..3.0, 0u8..3),
            moves in proptest::collection::vec((0u8..5, -1.0f64..1.0), 1..4),
            axes in proptest::collection::vec(-7.0f64..7.0, 1..4),
            width in 5.0f64..300.0,
            r in 0.1f64..3.0,
            cell_m in prop_oneof![Just(0.05f64), Just(0.1), 0.02f64..0.2],
            score in 0.0f32..1.0,
        ) {
            let geo = MapGeometry { size: 400, cell_m };
            let cfg = ValueMapConfig { sector_radius_m: r, sector_width_deg: width, ..Default::default() };
            let (mut a, mut b) = (ValueMap::new(geo, cfg), ValueMap::new(geo, cfg));
            let (mut la, mut lb) = (ChangeLog::default(), ChangeLog::default());
            // The first apex anywhere, on a cell's centre or on its corner; each next one
            // the same, moved along x only or y only (by up to a cell, or by a hair), or
            // anywhere; then the first again.
            let on = |v: f64| (v / cell_m).floor() * cell_m;
            let (x0, y0) = match start.2 {
                0 => (start.0, start.1),
                1 => (on(start.0) + cell_m / 2.0, on(start.1) + cell_m / 2.0),
                _ => (on(start.0), on(start.1)),
            };
            let mut apexes = vec![(x0, y0)];
            for &(kind, t) in &moves {
                let (x, y) = *apexes.last().unwrap();
                apexes.push(match kind {
                    0 => (x, y),
                    1 => (x + t * cell_m, y),
                    2 => (x, y + t * 1e-9),
                    3 => (x + t * 1e-9, y),
                    _ => (t * 3.0, -t * 2.0),
                });
            }
            apexes.push((x0, y0));
            for &(x, y) in &apexes {
                for (k, &axis) in axes.iter().enumerate() {
                    let score = (score + 0.1 * k as f32).min(1.0);
                    a.project_sector(x, y, axis, 0.0, score, &mut la);
                    b.project_sector_reference(x, y, axis, score, &mut lb);
                }
            }
            prop_assert!(la.bytes == lb.bytes, "logs differ ({} against {} bytes)", la.bytes.len(), lb.bytes.len());
            prop_assert_eq!(a.differs_from(&b), None);
        }
    }

    proptest! {
        // The frontier value's mean over the disc, with each column's offset taken once,
        // is the per-cell loop's bit for bit: on maps fused from random sectors, at random
        // points (on cell centres and corners too), radii from under a cell to past the
        // column table (which falls back to the per-cell loop), and near the map's edge.
        #[test]
        fn the_mean_around_a_point_is_the_per_cell_loops(
            sectors in proptest::collection::vec((-1.0f64..1.0, -1.0f64..1.0, -7.0f64..7.0, 0.0f32..1.0), 1..4),
            points in proptest::collection::vec((-2.6f64..2.6, -2.6f64..2.6, 0u8..3), 1..8),
            r in prop_oneof![0.01f64..0.2, 0.2f64..1.0, 1.5f64..2.0],
        ) {
            let geo = MapGeometry { size: 100, cell_m: 0.05 };
            let mut vm = ValueMap::new(geo, ValueMapConfig { sector_radius_m: 1.0, ..Default::default() });
            let mut log = ChangeLog::default();
            for &(x, y, axis, score) in &sectors {
                vm.project_sector(x, y, axis, 0.0, score, &mut log);
            }
            for &(x, y, kind) in &points {
                let on = |v: f64| (v / geo.cell_m).floor() * geo.cell_m;
                let (x, y) = match kind {
                    0 => (x, y),
                    1 => (on(x) + geo.cell_m / 2.0, on(y) + geo.cell_m / 2.0),
                    _ => (on(x), on(y)),
                };
                let (a, b) = (vm.mean_observed_within(x, y, r), vm.mean_observed_within_reference(x, y, r));
                prop_assert_eq!(a.to_bits(), b.to_bits(), "at ({}, {}) r {}", x, y, r);
            }
        }
    }

    /// The cone projections as first written: each cell's confidence from its own angle.
    fn project_cone_reference(vm: &mut ValueMap, cone: &Cone, fov: f32, score: f32, vlfm: bool, log: &mut ChangeLog) {
        for cell in &cone.cells {
            let idx = cell.idx as usize;
            if vlfm {
                let c = vlfm_confidence(cone.angle(cell), fov);
                if c < VLFM_DECISION_THRESHOLD && c < vm.conf[idx] {
                    continue;
                }
                vm.fuse_cell(idx, score, c, log);
            } else {
                let c = confidence(cell.dist, cone.angle(cell), fov, vm.cfg.lambda);
                vm.fuse_cell(idx, score, c, log);
            }
        }
    }

    proptest! {
        // Eq. (1)'s angular factor taken once per image column, and VLFM's whole confidence
        // likewise, fuse what each cell's own confidence fuses, bit for bit: columns inside
        // and outside the view and exactly on its edge, cells seen twice in one cone, and
        // several cones in a row (so cells fuse over earlier values, and VLFM's rule
        // compares with them).
        #[test]
        fn the_cone_projections_fuse_what_the_per_cell_confidence_fuses(
            fov in 0.1f32..3.0,
            angles in proptest::collection::vec((0u8..4, -1.6f32..1.6), 1..40),
            cones in proptest::collection::vec(proptest::collection::vec((0u32..60, 0.0f32..6.0, 0usize..40), 0..80), 1..4),
            score in 0.0f32..1.0,
            vlfm in any::<bool>(),
        ) {
            let geo = MapGeometry { size: 8, cell_m: 0.05 };
            let (mut a, mut b) = (ValueMap::new(geo, ValueMapConfig::default()), ValueMap::new(geo, ValueMapConfig::default()));
            let (mut la, mut lb) = (ChangeLog::default(), ChangeLog::default());
            let half = fov * 0.5;
            let col_angle: Vec<f32> = angles
                .iter()
                .map(|&(kind, t)| match kind {
                    0 => t.signum() * half,
                    1 => t.signum() * f32::from_bits(half.to_bits() + 1),
                    _ => t,
                })
                .collect();
            for (k, cells) in cones.iter().enumerate() {
                let cells = cells.iter().map(|&(idx, dist, col)| ConeCell { idx, dist, col: (col % col_angle.len()) as u32 }).collect();
                let cone = Cone { cells, col_angle: col_angle.clone() };
                let score = (score + 0.3 * k as f32).min(1.0);
                if vlfm {
                    a.project_cone_vlfm(&cone, fov, score, &mut la);
                } else {
                    a.project_cone(&cone, fov, score, &mut la);
                }
                project_cone_reference(&mut b, &cone, fov, score, vlfm, &mut lb);
            }
            prop_assert!(la.bytes == lb.bytes, "logs differ ({} against {} bytes)", la.bytes.len(), lb.bytes.len());
            prop_assert_eq!(a.differs_from(&b), None);
        }
    }

    #[test]
    fn eq1_known_values() {
        let fov = 79f32.to_radians();
        // On the axis at distance 0: full confidence.
        assert_eq!(confidence(0.0, 0.0, fov, 0.2), 1.0);
        // exp(−0.2·2) on the axis.
        assert!((confidence(2.0, 0.0, fov, 0.2) - crate::math::expf(-0.4)).abs() < 1e-6);
        // Half way to the edge: cos²(π/4) = 0.5.
        assert!((confidence(0.0, fov / 4.0, fov, 0.2) - 0.5).abs() < 1e-6);
        // At the edge and beyond: 0.
        assert!(confidence(1.0, fov / 2.0, fov, 0.2) < 1e-6);
        assert_eq!(confidence(1.0, fov, fov, 0.2), 0.0);
    }

    #[test]
    fn vlfm_confidence_has_a_floor_and_no_distance_term() {
        let fov = 79f32.to_radians();
        assert_eq!(vlfm_confidence(0.0, fov), 1.0);
        assert!((vlfm_confidence(fov / 4.0, fov) - 0.625).abs() < 1e-6);
        assert!((vlfm_confidence(fov / 2.0, fov) - 0.25).abs() < 1e-6);
        assert_eq!(vlfm_confidence(fov, fov), 0.0);
    }

    #[test]
    fn eq2_eq3_fusion() {
        // Equal confidences average the values; confidence stays.
        let (v, c) = fuse(0.2, 0.5, 0.8, 0.5);
        assert!((v - 0.5).abs() < 1e-6 && (c - 0.5).abs() < 1e-6);
        // A more confident re-observation pulls the value toward it.
        let (v, c) = fuse(0.2, 0.25, 0.8, 0.75);
        assert!((v - 0.65).abs() < 1e-6, "{v}");
        assert!((c - 0.625).abs() < 1e-6, "{c}");
        // An empty cell takes the observation as it is.
        assert_eq!(fuse(0.0, 0.0, 0.7, 0.3), (0.7, 0.3));
        // Zero confidence changes nothing.
        assert_eq!(fuse(0.4, 0.2, 0.9, 0.0), (0.4, 0.2));
    }

    #[test]
    fn sectors_point_where_they_should() {
        let geo = MapGeometry { size: 200, cell_m: 0.05 };
        let mut vm = ValueMap::new(geo, ValueMapConfig::default());
        let mut log = ChangeLog::default();
        vm.project_sector(0.0, 0.0, 0.0, std::f64::consts::FRAC_PI_2, 0.9, &mut log);
        let left = geo.cell(0.0, 1.0).unwrap();
        let right = geo.cell(0.0, -1.0).unwrap();
        assert!((vm.value(left) - 0.9).abs() < 1e-6 && vm.conf(left) > 0.5);
        assert_eq!(vm.conf(right), 0.0);
        assert!(vm.value_around(0.0, 1.0) > 0.89);
        assert_eq!(vm.value_around(0.0, -1.0), 0.0);
    }
}
