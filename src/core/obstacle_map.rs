//! Depth → height-filtered obstacles and the explored area (paper §II-A).
//!
//! Per frame, in one pass over the depth pixels ([`crate::core::depth_band`]): holes
//! (depth 0) are filled as "far"; every pixel nearer than the maximum range becomes a 3-D
//! point; points whose height lies in `[min_obstacle_height, max_obstacle_height]` mark
//! obstacle cells, and each column remembers its nearest obstacle depth. Then the view cone is rasterised over its own
//! bounding box only: a cell is explored when it lies inside the horizontal FOV and in
//! front of its column's nearest obstacle (the cone cut by obstacle shadows). The visible
//! cells, with their distance and angle from the optical axis, are kept for the value map.
//!
//! Promise: O(pixels + cells of the cone) per frame, never O(map); no allocation per
//! frame after the first; the result depends only on the inputs (portable math).

use crate::core::depth_band::{BandPixels, BandSpec};
use crate::core::grid::{CellRect, ChangeLog, MapGeometry};
use crate::math::{atanf, cos, sin, Pose2};
use crate::oracle::env::CameraSpec;
use crate::oracle::frame::Frame;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObstacleConfig {
    pub min_obstacle_height: f64,
    pub max_obstacle_height: f64,
    /// Obstacles are inflated by this radius into the planning map.
    pub agent_radius: f64,
}

impl Default for ObstacleConfig {
    fn default() -> Self {
        // VLFM uses 0.61–0.88 m for HM3D, where the navmesh already keeps the agent off low
        // furniture; the builtin houses have beds and tables below 0.61 m, so we start at
        // 0.15 m (still above any floor noise).
        ObstacleConfig { min_obstacle_height: 0.15, max_obstacle_height: 0.88, agent_radius: 0.18 }
    }
}

/// A cell seen in the current frame: its distance from the camera and the image column it
/// is seen through (its angle is that column's, [`Cone::angle`]).
#[derive(Debug, Clone, Copy)]
pub struct ConeCell {
    pub idx: u32,
    pub dist: f32,
    pub col: u32,
}

/// The last frame's view cone: the cells seen and, per image column, the angle from the
/// optical axis through the column's centre (radians, left positive). A cell's angle for
/// Eq. (1) is its column's, within half a pixel of the cell centre's own; kept per column,
/// so what depends on the angle alone is computed once per column, not once per cell.
#[derive(Debug, Clone, Default)]
pub struct Cone {
    pub cells: Vec<ConeCell>,
    pub col_angle: Vec<f32>,
}

impl Cone {
    /// The angle from the optical axis that `cell` is seen at.
    #[inline]
    pub fn angle(&self, cell: &ConeCell) -> f32 {
        self.col_angle[cell.col as usize]
    }
}

pub const FREE: u8 = 0;
pub const INFLATED: u8 = 1;
pub const OBSTACLE: u8 = 2;

/// Side of an obstacle block, in cells.
const BLOCK: usize = 4;
/// How far inside its block's edges a march sample must lie for the block to be stepped
/// over (metres; cell lookups round at the 1e-13-cell level).
const BLOCK_EPS_M: f64 = 1e-7;
/// The most a block's free reach ([`ObstacleMap::free_reach`]) counts: a march sample in
/// open space steps over a square of up to 2·8 − 1 = 15 blocks (3 m) a side at once, and
/// a new obstacle block lowers the reach of the 15×15 blocks around it. Blocks of 4 cells
/// and a reach of 8 beat 8 cells and 4 by 3 % on the mapping bench (the march nearer a
/// wall is looked up in smaller blocks) and by 1.3 % in instructions per builtin step.
const MAX_FREE_REACH: u8 = 8;

pub struct ObstacleMap {
    pub geo: MapGeometry,
    pub cfg: ObstacleConfig,
    /// Per cell: [`FREE`], [`INFLATED`] (within the agent radius of an obstacle) or
    /// [`OBSTACLE`] (which is inflated too). One layer, so the planner reads one byte.
    class: Vec<u8>,
    /// Per block of [`BLOCK`]×[`BLOCK`] cells, its free reach: 0 when it holds an obstacle
    /// cell; otherwise `r` (at most [`MAX_FREE_REACH`]) such that every block within `r − 1`
    /// blocks of it (the square of side 2r − 1 around it) holds none. The map-clipping march
    /// passes such a square without a cell lookup per sample.
    free_reach: Vec<u8>,
    /// Per block column (or row, the map being square): its cells' least and greatest x
    /// (or y), moved inwards by [`BLOCK_EPS_M`] — the box the march steps over.
    block_edges: Vec<(f64, f64)>,
    explored: Vec<u8>,
    disc: Vec<(i32, i32)>,
    /// Tight bounding box of every explored or obstacle cell (None before the first frame).
    pub known: Option<CellRect>,
    /// The last frame's view cone.
    pub cone: Cone,
    /// The last frame's cone bounding box grown by the inflation radius: where anything
    /// changed this step.
    pub dirty: Option<CellRect>,
    col_range: Vec<f32>,
    /// The band pass's buffers, for frames that arrive without it computed.
    band: BandPixels,
    /// Per image column: the lateral factor (cx − u − ½)/f (its angle is the cone's).
    col_lat: Vec<f64>,
    pub obstacle_cells: usize,
    pub explored_cells: usize,
}

/// What the band pass of a `width`×`height` frame from `cam` depends on.
pub fn band_spec(width: u32, height: u32, cam: &CameraSpec, cfg: &ObstacleConfig) -> BandSpec {
    BandSpec {
        width: width as usize,
        height: height as usize,
        focal: cam.focal(),
        cy: cam.cy(),
        camera_height: cam.height_m,
        max_depth: cam.max_depth as f32,
        min_height: cfg.min_obstacle_height,
        max_height: cfg.max_obstacle_height,
    }
}

/// The view cone's region in the map, for the cells worth testing: ahead of the camera at
/// (x, y) looking along (c, s) = (cos yaw, sin yaw), at most `reach` ahead, and between the
/// image's edge columns (a point at `fw` ahead and `lat` to the left is in the image when
/// `right · fw < lat ≤ left · fw`).
struct ConeView {
    x: f64,
    y: f64,
    c: f64,
    s: f64,
    left: f64,
    right: f64,
    reach: f64,
}

impl ConeView {
    /// The cells `lo..=hi` of the map row whose cell centres lie at `y` (clipped to `rect`'s
    /// columns) outside which no cell can pass the cone's test: each of the region's four
    /// half-planes bounds the row's x on one side, widened by two cells, far beyond the
    /// test's rounding; a half-plane nearly parallel to the row bounds nothing, and rows
    /// within reach of the agent's own cell keep it. Empty (lo > hi) when no cell can pass.
    fn row_span(&self, geo: MapGeometry, rect: CellRect, y: f64) -> (usize, usize) {
        let m = geo.cell_m;
        let dy = y - self.y;
        let (mut xlo, mut xhi) = (f64::NEG_INFINITY, f64::INFINITY);
        // a·dx + b ≤ 0 for the cell centres that pass, dx = x − self.x.
        let mut keep = |a: f64, b: f64| {
            if a > 1e-9 {
                xhi = xhi.min(-b / a);
            } else if a < -1e-9 {
                xlo = xlo.max(-b / a);
            }
        };
        let (c, s) = (self.c, self.s);
        // Ahead (fw = c·dx + s·dy > 0), within reach (fw ≤ reach), left of the right edge
        // (right·fw − lat < 0) and right of the left edge (lat − left·fw ≤ 0), where
        // lat = −s·dx + c·dy.
        keep(-c, -s * dy);
        keep(c, s * dy - self.reach);
        keep(self.right * c + s, (self.right * s - c) * dy);
        keep(-s - self.left * c, (c - self.left * s) * dy);
        if dy.abs() < 2.0 * m {
            // The agent's own cell (within a cell of it) is seen whatever the view.
            xlo = xlo.min(-m);
            xhi = xhi.max(m);
        }
        // Cell i's centre lies at dx = (i − N/2 + ½)·m − self.x.
        let at = |dx: f64| (dx + self.x) / m + geo.half() - 0.5;
        let (lo, hi) = (at(xlo) - 2.0, at(xhi) + 2.0);
        if lo.is_nan() || hi.is_nan() {
            // Only from a pose that is not finite: nothing is known, test every cell.
            return (rect.i0, rect.i1);
        }
        if lo > hi || hi < rect.i0 as f64 || lo > rect.i1 as f64 {
            return (rect.i0 + 1, rect.i0);
        }
        let lo = if lo > rect.i0 as f64 { lo as usize } else { rect.i0 };
        let hi = if hi < rect.i1 as f64 { hi as usize + 1 } else { rect.i1 };
        (lo, hi.min(rect.i1))
    }
}

impl ObstacleMap {
    pub fn new(geo: MapGeometry, cfg: ObstacleConfig) -> Self {
        let r = (cfg.agent_radius / geo.cell_m).ceil() as i32;
        let mut disc = Vec::new();
        for dj in -r..=r {
            for di in -r..=r {
                let d = ((di * di + dj * dj) as f64).sqrt() * geo.cell_m;
                if d <= cfg.agent_radius + 1e-9 {
                    disc.push((di, dj));
                }
            }
        }
        let n = geo.cells();
        ObstacleMap {
            geo,
            cfg,
            class: vec![FREE; n],
            free_reach: vec![MAX_FREE_REACH; geo.size.div_ceil(BLOCK) * geo.size.div_ceil(BLOCK)],
            block_edges: (0..geo.size.div_ceil(BLOCK))
                .map(|b| {
                    let edge = |c: usize| (c as f64 - geo.half()) * geo.cell_m;
                    (edge(b * BLOCK) + BLOCK_EPS_M, edge(((b + 1) * BLOCK).min(geo.size)) - BLOCK_EPS_M)
                })
                .collect(),
            explored: vec![0; n],
            disc,
            known: None,
            cone: Cone::default(),
            dirty: None,
            col_range: Vec::new(),
            band: BandPixels::default(),
            col_lat: Vec::new(),
            obstacle_cells: 0,
            explored_cells: 0,
        }
    }

    /// Back to the map [`ObstacleMap::new`] makes, its layers kept: every cell written
    /// lies in the known box (explored and obstacle cells) grown by the inflation disc's
    /// radius (the inflated margin), so only that box is cleared — a few hundred kB, not
    /// the 2 MB of a fresh map's zeroed layers (test
    /// `a_cleared_map_is_a_new_one`).
    pub fn clear(&mut self) {
        let n = self.geo.size;
        if let Some(k) = self.known.take() {
            let r = self.disc.iter().map(|&(di, dj)| di.unsigned_abs().max(dj.unsigned_abs()) as usize).max().unwrap_or(0);
            let inflated = k.grow(r, n);
            inflated.fill(&mut self.class, n, FREE);
            k.fill(&mut self.explored, n, 0);
            // Every obstacle block lies in the known box, and lowered the reach of the blocks
            // up to MAX_FREE_REACH − 1 blocks from it.
            let nb = n.div_ceil(BLOCK);
            CellRect { i0: inflated.i0 / BLOCK, j0: inflated.j0 / BLOCK, i1: inflated.i1 / BLOCK, j1: inflated.j1 / BLOCK }
                .grow(MAX_FREE_REACH as usize - 1, nb)
                .fill(&mut self.free_reach, nb, MAX_FREE_REACH);
        }
        self.cone.cells.clear();
        self.dirty = None;
        self.col_range.clear();
        // Per-column caches of the camera: a later episode's may differ.
        self.col_lat.clear();
        self.cone.col_angle.clear();
        self.obstacle_cells = 0;
        self.explored_cells = 0;
    }

    /// Which state differs from `o`'s, if any (tests: a cleared map against a new one).
    #[cfg(test)]
    pub(crate) fn differs_from(&self, o: &ObstacleMap) -> Option<&'static str> {
        let cone = |m: &ObstacleMap| m.cone.cells.iter().map(|c| (c.idx, c.dist.to_bits(), m.cone.angle(c).to_bits())).collect::<Vec<_>>();
        crate::core::grid::first_failed([
            ("class", self.class == o.class),
            ("free_reach", self.free_reach == o.free_reach),
            ("explored", self.explored == o.explored),
            ("disc", self.disc == o.disc),
            ("known", self.known == o.known),
            ("cone", cone(self) == cone(o)),
            ("dirty", self.dirty == o.dirty),
            ("col_range", self.col_range.is_empty() == o.col_range.is_empty()),
            ("col_lat", self.col_lat.is_empty() == o.col_lat.is_empty() && self.cone.col_angle.is_empty() == o.cone.col_angle.is_empty()),
            ("counts", (self.obstacle_cells, self.explored_cells) == (o.obstacle_cells, o.explored_cells)),
        ])
    }

    #[inline]
    pub fn is_obstacle(&self, idx: usize) -> bool {
        self.class[idx] == OBSTACLE
    }
    /// Within the agent radius of an obstacle (obstacle cells included).
    #[inline]
    pub fn is_inflated(&self, idx: usize) -> bool {
        self.class[idx] != FREE
    }
    /// The cell classes ([`FREE`], [`INFLATED`], [`OBSTACLE`]), row-major.
    #[inline]
    pub fn classes(&self) -> &[u8] {
        &self.class
    }
    /// The explored layer (0: not yet seen, else seen), row-major.
    #[inline]
    pub fn explored_layer(&self) -> &[u8] {
        &self.explored
    }
    #[inline]
    pub fn is_explored(&self, idx: usize) -> bool {
        self.explored[idx] != 0
    }
    /// Free for the agent's disc according to what has been seen.
    #[inline]
    pub fn is_navigable(&self, idx: usize) -> bool {
        self.class[idx] == FREE
    }

    #[inline]
    fn grow_known_cell(&mut self, idx: usize) {
        let (i, j) = (idx % self.geo.size, idx / self.geo.size);
        self.known = Some(match self.known {
            Some(k) => CellRect { i0: k.i0.min(i), j0: k.j0.min(j), i1: k.i1.max(i), j1: k.j1.max(j) },
            None => CellRect { i0: i, j0: j, i1: i, j1: j },
        });
    }

    /// Marks one obstacle cell (and inflates it); logs it when new.
    pub fn add_obstacle(&mut self, idx: usize, log: &mut ChangeLog) {
        if self.class[idx] == OBSTACLE {
            return;
        }
        self.obstacle_cells += 1;
        log.cell(ChangeLog::OBSTACLE, idx);
        let s = self.geo.size as i32;
        let (i, j) = ((idx % self.geo.size) as i32, (idx / self.geo.size) as i32);
        for &(di, dj) in &self.disc {
            let (ni, nj) = (i + di, j + dj);
            if ni >= 0 && nj >= 0 && ni < s && nj < s {
                let k = (nj * s + ni) as usize;
                self.class[k] = self.class[k].max(INFLATED);
            }
        }
        self.class[idx] = OBSTACLE;
        self.take_block(i as usize / BLOCK, j as usize / BLOCK);
        self.grow_known_cell(idx);
    }

    /// Integrates one depth frame seen from `pose` (odometry frame). The frame's band
    /// pixels ([`crate::core::depth_band`]) are taken from the frame when they were
    /// computed ahead for this camera and band, and computed here otherwise.
    pub fn update(&mut self, frame: &Frame, cam: &CameraSpec, pose: &Pose2, log: &mut ChangeLog) {
        let w = frame.width as usize;
        let f = cam.focal();
        let cx = cam.cx();
        let (s, c) = (sin(pose.yaw), cos(pose.yaw));
        if self.col_lat.len() != w || self.cone.col_angle.len() != w {
            self.col_lat = (0..w).map(|u| (cx - (u as f64 + 0.5)) / f).collect();
            self.cone.col_angle = self.col_lat.iter().map(|&l| atanf(l as f32)).collect();
        }
        let spec = band_spec(frame.width, frame.height, cam, &self.cfg);
        let mut own = std::mem::take(&mut self.band);
        let band = match frame.ahead::<BandPixels>() {
            Some(b) if b.spec() == Some(spec) => b,
            _ => {
                own.compute(&frame.depth, spec);
                &own
            }
        };
        self.col_range.clear();
        self.col_range.extend_from_slice(band.col_range());
        let inv = 1.0 / self.geo.cell_m;
        for &(u, d) in band.pixels() {
            let dd = d as f64;
            let lat = self.col_lat[u as usize] * dd;
            let x = pose.x + c * dd - s * lat;
            let y = pose.y + s * dd + c * lat;
            if let Some(idx) = self.geo.cell_mul(inv, x, y) {
                // Most in-band pixels land on a cell marked already: test inline.
                if self.class[idx] != OBSTACLE {
                    self.add_obstacle(idx, log);
                }
            }
        }
        self.band = own;
        self.rasterize_cone(cam, pose, log);
    }

    /// The view cone cut by each column's nearest obstacle → explored cells + `cone`.
    fn rasterize_cone(&mut self, cam: &CameraSpec, pose: &Pose2, log: &mut ChangeLog) {
        self.rasterize_cone_with(cam, pose, log, true);
    }

    /// [`Self::rasterize_cone`]; without `spans` every cell of the bounding box is tested
    /// (the reference the row spans are tested against).
    fn rasterize_cone_with(&mut self, cam: &CameraSpec, pose: &Pose2, log: &mut ChangeLog, spans: bool) {
        self.cone.cells.clear();
        let geo = self.geo;
        let f = cam.focal();
        let cx = cam.cx();
        let w = cam.width as f64;
        let (s, c) = (sin(pose.yaw), cos(pose.yaw));
        self.clip_by_map(cam, pose);
        // In z-depth terms the visible region is a triangle: forward ≤ R, |lateral| ≤
        // forward · tan(HFOV/2). Rasterise its bounding box only.
        let r_max = self.col_range.iter().fold(0.0f32, |a, &b| a.max(b)) as f64;
        let t = cx / f;
        let corners = [(0.0, 0.0), (r_max, r_max * t), (r_max, -r_max * t)];
        let (mut x0, mut y0, mut x1, mut y1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for (fw, lat) in corners {
            let (x, y) = (pose.x + c * fw - s * lat, pose.y + s * fw + c * lat);
            x0 = x0.min(x);
            y0 = y0.min(y);
            x1 = x1.max(x);
            y1 = y1.max(y);
        }
        let m = geo.cell_m;
        // The cone holds the cells whose centres lie in the triangle, at most its area
        // plus its perimeter in cells: reserved for the camera's whole range at once, so a
        // wider view late in an episode never grows the buffer (capacity only; no result
        // depends on it).
        let r = cam.max_depth.max(r_max);
        let bound = (r * r * t / (m * m) + 2.0 * r * ((1.0 + t * t).sqrt() + t) / m) as usize + 4;
        self.cone.cells.reserve(bound.saturating_sub(self.cone.cells.capacity()));
        let rect = geo.rect_around((x0 + x1) / 2.0, (y0 + y1) / 2.0, 0.0);
        let rect = crate::core::grid::CellRect {
            i0: geo.rect_around(x0 - m, y0 - m, 0.0).i0,
            j0: geo.rect_around(x0 - m, y0 - m, 0.0).j0,
            i1: geo.rect_around(x1 + m, y1 + m, 0.0).i1,
            j1: geo.rect_around(x1 + m, y1 + m, 0.0).j1,
        }
        .union(&rect);
        let view = ConeView { x: pose.x, y: pose.y, c, s, left: cx / f, right: (cx - w) / f, reach: r_max };
        for j in rect.j0..=rect.j1 {
            // Camera-frame coordinates of the row's first cell, then constant steps.
            let (x, y) = geo.center_ij(rect.i0, j);
            let (dx, dy) = (x - pose.x, y - pose.y);
            let mut fw = c * dx + s * dy;
            let mut lat = -s * dx + c * dy;
            let (dfw, dlat) = (c * m, -s * m);
            let (lo, hi) = if spans { view.row_span(geo, rect, y) } else { (rect.i0, rect.i1) };
            // The cells before the span are not tested, but their steps are still taken:
            // every cell's coordinates are the same sums as the reference's.
            for _ in rect.i0..lo {
                fw += dfw;
                lat += dlat;
            }
            for i in lo..=hi {
                let (cfw, clat) = (fw, lat);
                fw += dfw;
                lat += dlat;
                let idx = j * geo.size + i;
                if cfw <= 1e-9 {
                    // The agent's own cell is always seen.
                    if cfw * cfw + clat * clat < m * m {
                        self.mark_explored(idx, log);
                    }
                    continue;
                }
                let u = cx - f * clat / cfw;
                if u < 0.0 || u >= w || cfw > self.col_range[u as usize] as f64 {
                    continue;
                }
                self.mark_explored(idx, log);
                let dist = (cfw * cfw + clat * clat).sqrt();
                // θ of Eq. (1) is the angle of the image column the cell is seen through.
                self.cone.cells.push(ConeCell { idx: idx as u32, dist: dist as f32, col: u as u32 });
            }
        }
        let r = (self.cfg.agent_radius / geo.cell_m).ceil() as usize + 1;
        self.dirty = Some(rect.grow(r, geo.size));
    }

    /// Cuts each column's free range at the first obstacle already on the map along it
    /// (VLFM's fog of war is cut by the map too): a frame of holes or of clipped readings —
    /// the camera right against a cabinet — must not reveal space behind known walls. One
    /// ray per group of columns, so the angular step stays under half a cell at 5 m.
    fn clip_by_map(&mut self, cam: &CameraSpec, pose: &Pose2) {
        self.clip_by_map_with(cam, pose, true);
    }

    /// [`Self::clip_by_map`]; without `skip_blocks` every sample is looked up (the
    /// reference the block skipping is tested against).
    fn clip_by_map_with(&mut self, cam: &CameraSpec, pose: &Pose2, skip_blocks: bool) {
        let geo = self.geo;
        let w = cam.width as usize;
        let f = cam.focal();
        let cx = cam.cx();
        let group = (w / 256).max(1);
        let (s, c) = (sin(pose.yaw), cos(pose.yaw));
        let step = geo.cell_m * 0.5;
        let inv = 1.0 / geo.cell_m;
        let mut u0 = 0;
        while u0 < w {
            let u1 = (u0 + group).min(w);
            let reach = self.col_range[u0..u1].iter().fold(0.0f32, |a, &b| a.max(b)) as f64;
            let uc = (u0 + u1) as f64 / 2.0;
            let l = (cx - uc) / f;
            let (dx, dy) = (c - s * l, s + c * l);
            // Where the ray leaves a block is found with these (see `block_exit`).
            let inv_d = (1.0 / dx, 1.0 / dy);
            // March in forward-depth units from just beyond the agent's own disc. Where a
            // sample lies in a block without obstacles, the samples up to where the ray
            // leaves the obstacle-free square of blocks around it cannot cut, so they are
            // stepped over (the same sums, so the same samples; see `block_exit`).
            let mut fw = self.cfg.agent_radius.max(step);
            let inc = step / (1.0 + l * l).sqrt();
            let mut cut = f64::INFINITY;
            while fw <= reach {
                let (x, y) = (pose.x + dx * fw, pose.y + dy * fw);
                if let Some((i, j)) = geo.cell_ij_mul(inv, x, y) {
                    if self.class[j * geo.size + i] == OBSTACLE {
                        cut = fw;
                        break;
                    }
                    if let Some(until) = self.block_exit((i, j), (x, y), (pose.x, pose.y), (dx, dy), inv_d).filter(|_| skip_blocks) {
                        fw += inc;
                        while fw < until && fw <= reach {
                            fw += inc;
                        }
                        continue;
                    }
                }
                fw += inc;
            }
            if cut.is_finite() {
                for r in &mut self.col_range[u0..u1] {
                    *r = r.min(cut as f32);
                }
            }
            u0 = u1;
        }
    }

    /// Block `(bi, bj)` now holds an obstacle: its free reach and that of the blocks
    /// around it drop to their distance from it (Chebyshev, in blocks), where that is less.
    fn take_block(&mut self, bi: usize, bj: usize) {
        let nb = self.block_edges.len();
        if self.free_reach[bj * nb + bi] == 0 {
            return;
        }
        let k = MAX_FREE_REACH as usize - 1;
        for cj in bj.saturating_sub(k)..=(bj + k).min(nb - 1) {
            for ci in bi.saturating_sub(k)..=(bi + k).min(nb - 1) {
                let dist = ci.abs_diff(bi).max(cj.abs_diff(bj)) as u8;
                let r = &mut self.free_reach[cj * nb + ci];
                *r = (*r).min(dist);
            }
        }
    }

    /// For a march sample at `p` in cell `(i, j)` along the ray `o + t·d`: when the cell's
    /// block has a free reach `r` > 0 and `p` lies inside the square of blocks within
    /// `r − 1` of it (clipped to the map) shrunk by [`BLOCK_EPS_M`], a ray parameter below
    /// which every point of the ray beyond `p` stays inside that shrunk square. Such points
    /// are farther than the margin from the square's edges (a convex box), far beyond the
    /// rounding of a cell lookup, so each falls in a cell of one of its obstacle-free
    /// blocks. `inv_d` is `1/d` per axis: a product instead of a quotient moves the exit
    /// by a few ulps, far inside the 1e-9 it is pulled back by.
    #[inline]
    fn block_exit(&self, (i, j): (usize, usize), p: (f64, f64), o: (f64, f64), d: (f64, f64), inv_d: (f64, f64)) -> Option<f64> {
        let nb = self.block_edges.len();
        let (bi, bj) = (i / BLOCK, j / BLOCK);
        let r = self.free_reach[bj * nb + bi] as usize;
        if r == 0 {
            return None;
        }
        let k = r - 1;
        let (x0, x1) = (self.block_edges[bi.saturating_sub(k)].0, self.block_edges[(bi + k).min(nb - 1)].1);
        let (y0, y1) = (self.block_edges[bj.saturating_sub(k)].0, self.block_edges[(bj + k).min(nb - 1)].1);
        if !(p.0 > x0 && p.0 < x1 && p.1 > y0 && p.1 < y1) {
            return None;
        }
        let exit = |o: f64, d: f64, inv: f64, lo: f64, hi: f64| {
            if d > 0.0 {
                (hi - o) * inv
            } else if d < 0.0 {
                (lo - o) * inv
            } else {
                f64::INFINITY
            }
        };
        Some(exit(o.0, d.0, inv_d.0, x0, x1).min(exit(o.1, d.1, inv_d.1, y0, y1)) - 1e-9)
    }

    #[inline]
    fn mark_explored(&mut self, idx: usize, log: &mut ChangeLog) {
        if self.explored[idx] == 0 {
            self.explored[idx] = 1;
            self.explored_cells += 1;
            self.grow_known_cell(idx);
            log.cell(ChangeLog::EXPLORED, idx);
        }
    }

    /// Marks the agent's surroundings explored (before the first frame, the agent stands
    /// on known-free floor).
    pub fn mark_free_disc(&mut self, x: f64, y: f64, r: f64, log: &mut ChangeLog) {
        let rect = self.geo.rect_around(x, y, r);
        for j in rect.j0..=rect.j1 {
            for i in rect.i0..=rect.i1 {
                let (cx, cy) = self.geo.center_ij(i, j);
                if (cx - x) * (cx - x) + (cy - y) * (cy - y) <= r * r {
                    self.mark_explored(j * self.geo.size + i, log);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        // Stepping over obstacle-free squares of blocks cuts every column exactly where
        // looking up every sample does: rays from near the middle of a 10–12 m map reach
        // its edges, where the squares are clipped (some sizes end in a partial block),
        // and some maps are cleared ones that held other walls before.
        #[test]
        fn block_skipping_changes_no_cut(
            x in -2.0f64..2.0, y in -2.0f64..2.0, yaw in -7.0f64..7.0,
            walls in proptest::collection::vec((-4.0f64..4.0, -4.0f64..4.0, 0usize..40, 0usize..4), 0..12),
            before in proptest::collection::vec((-4.0f64..4.0, -4.0f64..4.0, 0usize..40, 0usize..4), 0..12),
            reach in proptest::collection::vec(0.3f32..5.0, 64),
            axis_aligned in any::<bool>(),
            size in prop_oneof![Just(240usize), 200usize..250],
            cleared in any::<bool>(),
        ) {
            let (mut m, _) = if !cleared {
                walled_map_sized(size, &walls)
            } else {
                let (mut m, mut log) = walled_map_sized(size, &before);
                m.clear();
                for c in wall_cells(m.geo, &walls) {
                    m.add_obstacle(c, &mut log);
                }
                (m, log)
            };
            let yaw = if axis_aligned { (yaw / std::f64::consts::FRAC_PI_2).round() * std::f64::consts::FRAC_PI_2 } else { yaw };
            let pose = Pose2::new(x, y, yaw);
            let cam = CameraSpec::with_resolution(64, 48);
            let (mut a, mut b) = (m.col_range.clone(), m.col_range.clone());
            m.col_range = reach.clone();
            m.clip_by_map_with(&cam, &pose, true);
            std::mem::swap(&mut a, &mut m.col_range);
            m.col_range = reach.clone();
            m.clip_by_map_with(&cam, &pose, false);
            std::mem::swap(&mut b, &mut m.col_range);
            let bits = |v: &[f32]| v.iter().map(|r| r.to_bits()).collect::<Vec<_>>();
            prop_assert_eq!(bits(&a), bits(&b));
        }

        // Testing only each row's span of the view cone marks, logs and keeps the cells,
        // distances and columns that testing the whole bounding box does, in its order:
        // any heading (some along the axes), reaches cut by walls, narrow and odd-width
        // images, the agent on a cell's centre or corner.
        #[test]
        fn the_cone_row_spans_change_nothing(
            x in -2.0f64..2.0, y in -2.0f64..2.0, yaw in -7.0f64..7.0,
            walls in proptest::collection::vec((-4.0f64..4.0, -4.0f64..4.0, 0usize..40, 0usize..4), 0..12),
            reach in proptest::collection::vec(prop_oneof![0.01f32..5.0, Just(5.0f32)], 80),
            width in prop_oneof![Just(64u32), 1u32..80],
            place in 0u8..4,
        ) {
            let ((mut a, mut la), (mut b, mut lb)) = (walled_map(&walls), walled_map(&walls));
            let on = |v: f64| (v / 0.05).floor() * 0.05;
            let (x, y, yaw) = match place {
                0 => (x, y, yaw),
                1 => (x, y, (yaw / std::f64::consts::FRAC_PI_2).round() * std::f64::consts::FRAC_PI_2),
                2 => (on(x) + 0.025, on(y) + 0.025, yaw),
                _ => (on(x), on(y), yaw),
            };
            let pose = Pose2::new(x, y, yaw);
            let cam = CameraSpec::with_resolution(width, 48);
            for m in [&mut a, &mut b] {
                m.col_range = reach[..width as usize].to_vec();
                m.cone.col_angle = (0..width).map(|u| u as f32).collect();
            }
            a.rasterize_cone_with(&cam, &pose, &mut la, true);
            b.rasterize_cone_with(&cam, &pose, &mut lb, false);
            let cells = |m: &ObstacleMap| m.cone.cells.iter().map(|c| (c.idx, c.dist.to_bits(), c.col)).collect::<Vec<_>>();
            prop_assert!(!cells(&b).is_empty());
            prop_assert_eq!(cells(&a), cells(&b));
            prop_assert!(la.bytes == lb.bytes, "logs differ ({} against {} bytes)", la.bytes.len(), lb.bytes.len());
            prop_assert_eq!(a.differs_from(&b), None);
        }

        // A frame whose band pass was computed ahead (a replay's read-ahead) updates the
        // map exactly as one the map passes itself; one computed for another band is
        // passed again, not trusted.
        #[test]
        fn band_computed_ahead_changes_nothing(
            depth in proptest::collection::vec(prop_oneof![Just(0.0f32), 0.2f32..5.0], 32 * 24),
            x in -1.0f64..1.0, yaw in -7.0f64..7.0,
        ) {
            let geo = MapGeometry { size: 200, cell_m: 0.05 };
            let cam = CameraSpec::with_resolution(32, 24);
            let pose = Pose2::new(x, 0.3, yaw);
            let plain = Frame::new(32, 24, vec![0; 32 * 24 * 3], depth.clone(), None);
            let ahead = Frame::new(32, 24, vec![0; 32 * 24 * 3], depth.clone(), None);
            crate::core::depth_band::prepare(&ahead, band_spec(32, 24, &cam, &ObstacleConfig::default()));
            let other = Frame::new(32, 24, vec![0; 32 * 24 * 3], depth, None);
            crate::core::depth_band::prepare(&other, BandSpec { min_height: 0.5, ..band_spec(32, 24, &cam, &ObstacleConfig::default()) });
            let mut logs = Vec::new();
            for f in [&plain, &ahead, &other] {
                let mut m = ObstacleMap::new(geo, ObstacleConfig::default());
                let mut log = ChangeLog::default();
                m.update(f, &cam, &pose, &mut log);
                logs.push((log.bytes, m.classes().to_vec(), m.cone.cells.len()));
            }
            prop_assert_eq!(&logs[0], &logs[1]);
            prop_assert_eq!(&logs[0], &logs[2]);
        }
    }

    /// A 240×240 map at 5 cm holding short wall segments `(x, y, length in cells,
    /// direction)` (some along the axes, where rays can run along block edges), and the
    /// log of their cells.
    fn walled_map(walls: &[(f64, f64, usize, usize)]) -> (ObstacleMap, ChangeLog) {
        walled_map_sized(240, walls)
    }

    /// [`walled_map`] on a map `size` cells a side.
    fn walled_map_sized(size: usize, walls: &[(f64, f64, usize, usize)]) -> (ObstacleMap, ChangeLog) {
        let geo = MapGeometry { size, cell_m: 0.05 };
        let mut m = ObstacleMap::new(geo, ObstacleConfig::default());
        let mut log = ChangeLog::default();
        for c in wall_cells(geo, walls) {
            m.add_obstacle(c, &mut log);
        }
        (m, log)
    }

    /// The cells of [`walled_map`]'s wall segments on a map of `geo`.
    fn wall_cells(geo: MapGeometry, walls: &[(f64, f64, usize, usize)]) -> Vec<usize> {
        let mut cells = Vec::new();
        for &(wx, wy, len, dir) in walls {
            let (sx, sy) = [(1.0, 0.0), (0.0, 1.0), (0.7, 0.7), (0.7, -0.7)][dir];
            cells.extend((0..len).filter_map(|k| geo.cell(wx + sx * k as f64 * 0.05, wy + sy * k as f64 * 0.05)));
        }
        cells
    }

    /// A synthetic frame: a wall at z-depth 2 m across the whole image.
    fn wall_frame(cam: &CameraSpec, depth: f32) -> Frame {
        let mut fr = Frame::blank(cam.width, cam.height);
        for d in fr.depth.iter_mut() {
            *d = depth;
        }
        fr
    }

    #[test]
    fn a_wall_ahead_becomes_obstacles_and_cuts_the_cone() {
        let cam = CameraSpec::with_resolution(80, 60);
        let mut m = ObstacleMap::new(MapGeometry { size: 200, cell_m: 0.05 }, ObstacleConfig::default());
        let mut log = ChangeLog::default();
        m.update(&wall_frame(&cam, 2.0), &cam, &Pose2::default(), &mut log);
        let ahead = m.geo.cell(2.01, 0.0).unwrap();
        assert!(m.is_obstacle(ahead));
        assert!(m.is_explored(m.geo.cell(1.0, 0.0).unwrap()));
        // Beyond the wall nothing is explored.
        assert!(!m.is_explored(m.geo.cell(3.0, 0.0).unwrap()));
        // Behind the agent nothing is explored.
        assert!(!m.is_explored(m.geo.cell(-1.0, 0.0).unwrap()));
        assert!(m.cone.cells.iter().all(|c| m.cone.angle(c).abs() <= (79f32.to_radians() / 2.0) + 0.01));
    }

    #[test]
    fn far_readings_and_holes_make_no_obstacles() {
        let cam = CameraSpec::with_resolution(80, 60);
        let mut m = ObstacleMap::new(MapGeometry { size: 300, cell_m: 0.05 }, ObstacleConfig::default());
        let mut log = ChangeLog::default();
        m.update(&wall_frame(&cam, 5.0), &cam, &Pose2::default(), &mut log);
        m.update(&wall_frame(&cam, 0.0), &cam, &Pose2::default(), &mut log);
        assert_eq!(m.obstacle_cells, 0);
        assert!(m.is_explored(m.geo.cell(4.5, 0.0).unwrap()));
    }
}
