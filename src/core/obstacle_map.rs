//! Depth → height-filtered obstacles and the explored area (paper §II-A).
//!
//! Per frame, in one pass over the depth pixels: holes (depth 0) are filled as "far";
//! every pixel nearer than the maximum range becomes a 3-D point; points whose height lies
//! in `[min_obstacle_height, max_obstacle_height]` mark obstacle cells, and each column
//! remembers its nearest obstacle depth. Then the view cone is rasterised over its own
//! bounding box only: a cell is explored when it lies inside the horizontal FOV and in
//! front of its column's nearest obstacle (the cone cut by obstacle shadows). The visible
//! cells, with their distance and angle from the optical axis, are kept for the value map.
//!
//! Promise: O(pixels + cells of the cone) per frame, never O(map); no allocation per
//! frame after the first; the result depends only on the inputs (portable math).

use crate::core::grid::{CellRect, ChangeLog, MapGeometry};
use crate::math::{atanf, cos, sin, Pose2};
use crate::oracle::env::{CameraSpec, Frame};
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

/// A cell seen in the current frame: distance from the camera and angle from the optical
/// axis (radians, left positive), for Eq. (1).
#[derive(Debug, Clone, Copy)]
pub struct ConeCell {
    pub idx: u32,
    pub dist: f32,
    pub angle: f32,
}

pub struct ObstacleMap {
    pub geo: MapGeometry,
    pub cfg: ObstacleConfig,
    obstacle: Vec<u8>,
    inflated: Vec<u8>,
    explored: Vec<u8>,
    disc: Vec<(i32, i32)>,
    /// Bounding box of everything observed so far (None before the first frame).
    pub known: Option<CellRect>,
    /// Cells of the last frame's view cone.
    pub cone: Vec<ConeCell>,
    /// The last frame's cone bounding box grown by the inflation radius: where anything
    /// changed this step.
    pub dirty: Option<CellRect>,
    col_range: Vec<f32>,
    pub obstacle_cells: usize,
    pub explored_cells: usize,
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
            obstacle: vec![0; n],
            inflated: vec![0; n],
            explored: vec![0; n],
            disc,
            known: None,
            cone: Vec::new(),
            dirty: None,
            col_range: Vec::new(),
            obstacle_cells: 0,
            explored_cells: 0,
        }
    }

    #[inline]
    pub fn is_obstacle(&self, idx: usize) -> bool {
        self.obstacle[idx] != 0
    }
    #[inline]
    pub fn is_inflated(&self, idx: usize) -> bool {
        self.inflated[idx] != 0
    }
    #[inline]
    pub fn is_explored(&self, idx: usize) -> bool {
        self.explored[idx] != 0
    }
    /// Free for the agent's disc according to what has been seen.
    #[inline]
    pub fn is_navigable(&self, idx: usize) -> bool {
        self.obstacle[idx] == 0 && self.inflated[idx] == 0
    }

    fn grow_known(&mut self, r: CellRect) {
        self.known = Some(match self.known {
            Some(k) => k.union(&r),
            None => r,
        });
    }

    /// Marks one obstacle cell (and inflates it); logs it when new.
    pub fn add_obstacle(&mut self, idx: usize, log: &mut ChangeLog) {
        if self.obstacle[idx] != 0 {
            return;
        }
        self.obstacle[idx] = 1;
        self.obstacle_cells += 1;
        log.cell(ChangeLog::OBSTACLE, idx);
        let s = self.geo.size as i32;
        let (i, j) = ((idx % self.geo.size) as i32, (idx / self.geo.size) as i32);
        for &(di, dj) in &self.disc {
            let (ni, nj) = (i + di, j + dj);
            if ni >= 0 && nj >= 0 && ni < s && nj < s {
                self.inflated[(nj * s + ni) as usize] = 1;
            }
        }
        let r = (self.cfg.agent_radius / self.geo.cell_m).ceil() as usize;
        let cr = CellRect { i0: i as usize, j0: j as usize, i1: i as usize, j1: j as usize }.grow(r, self.geo.size);
        self.grow_known(cr);
    }

    /// Integrates one depth frame seen from `pose` (odometry frame).
    pub fn update(&mut self, frame: &Frame, cam: &CameraSpec, pose: &Pose2, log: &mut ChangeLog) {
        let (w, h) = (frame.width as usize, frame.height as usize);
        let f = cam.focal();
        let (cx, cy) = (cam.cx(), cam.cy());
        let ch = cam.height_m;
        let max_d = cam.max_depth as f32;
        let (s, c) = (sin(pose.yaw), cos(pose.yaw));
        self.col_range.clear();
        self.col_range.resize(w, max_d);
        let (hmin, hmax) = (self.cfg.min_obstacle_height, self.cfg.max_obstacle_height);
        let far = max_d - 1e-3;
        for v in 0..h {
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
            if dlo > dhi {
                continue;
            }
            let row = &frame.depth[v * w..(v + 1) * w];
            for (u, &d) in row.iter().enumerate() {
                // A hole (0) is filled as "far": it never makes an obstacle.
                if d < dlo || d > dhi || d <= 0.0 {
                    continue;
                }
                if d < self.col_range[u] {
                    self.col_range[u] = d;
                }
                let dd = d as f64;
                let lat = (cx - (u as f64 + 0.5)) / f * dd;
                let x = pose.x + c * dd - s * lat;
                let y = pose.y + s * dd + c * lat;
                if let Some(idx) = self.geo.cell(x, y) {
                    self.add_obstacle(idx, log);
                }
            }
        }
        self.rasterize_cone(cam, pose, log);
    }

    /// The view cone cut by each column's nearest obstacle → explored cells + `cone`.
    fn rasterize_cone(&mut self, cam: &CameraSpec, pose: &Pose2, log: &mut ChangeLog) {
        self.cone.clear();
        let geo = self.geo;
        let f = cam.focal();
        let cx = cam.cx();
        let w = cam.width as f64;
        let max_d = cam.max_depth;
        let half_fov = crate::math::deg(cam.hfov_deg) / 2.0;
        let rect = geo.rect_around(pose.x, pose.y, max_d / crate::math::cos(half_fov) + geo.cell_m);
        let (s, c) = (sin(pose.yaw), cos(pose.yaw));
        let mut any = false;
        for j in rect.j0..=rect.j1 {
            for i in rect.i0..=rect.i1 {
                let (x, y) = geo.center_ij(i, j);
                let (dx, dy) = (x - pose.x, y - pose.y);
                let fw = c * dx + s * dy;
                let lat = -s * dx + c * dy;
                let idx = j * geo.size + i;
                let dist = (fw * fw + lat * lat).sqrt();
                if fw <= 1e-9 {
                    // The agent's own cell is always seen.
                    if dist < geo.cell_m {
                        self.mark_explored(idx, log);
                    }
                    continue;
                }
                let u = cx - f * lat / fw;
                if u < 0.0 || u >= w {
                    continue;
                }
                let range = self.col_range[u as usize] as f64;
                if fw > range {
                    continue;
                }
                self.mark_explored(idx, log);
                any = true;
                self.cone.push(ConeCell { idx: idx as u32, dist: dist as f32, angle: atanf((lat / fw) as f32) });
            }
        }
        let r = (self.cfg.agent_radius / geo.cell_m).ceil() as usize + 1;
        let dirty = rect.grow(r, geo.size);
        self.dirty = Some(dirty);
        if any {
            self.grow_known(rect);
        }
    }

    #[inline]
    fn mark_explored(&mut self, idx: usize, log: &mut ChangeLog) {
        if self.explored[idx] == 0 {
            self.explored[idx] = 1;
            self.explored_cells += 1;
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
        self.grow_known(rect);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        assert!(m.cone.iter().all(|c| c.angle.abs() <= (79f32.to_radians() / 2.0) + 0.01));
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
