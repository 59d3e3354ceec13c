//! Goal navigation (paper §II-D): from a verified detection to supplementary waypoints.
//!
//! 1. The object's mask pixels (from the segmenter; the FBE baseline uses the detection
//!    box) are back-projected with depth into map points.
//! 2. Candidate cells: navigable map cells within `near_m` of an object point whose value
//!    on the value map exceeds `value_threshold` (0.8 in the paper).
//! 3. The candidates are clustered with k-means (k ≤ `max_clusters`, deterministic
//!    farthest-point initialisation, fixed iteration count) — the paper's "KNN
//!    clustering"; the cluster centres, snapped to their nearest candidate so they are
//!    navigable, are the supplementary waypoints.
//! 4. When no cell passes the value threshold, the navigable cells near the object are
//!    used instead, so a detection far from any valued cell is still approached.
//!
//! The agent then navigates to the waypoints and stops once its estimated distance to the
//! nearest object point is within `stop_m` (below the 1 m success radius).

use crate::core::grid::MapGeometry;
use crate::core::obstacle_map::ObstacleMap;
use crate::core::value_map::ValueMap;
use crate::math::{cos, sin, Pose2};
use crate::oracle::env::CameraSpec;
use crate::oracle::frame::Frame;
use crate::oracle::segmenter::Mask;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ApproachConfig {
    pub detection_threshold: f32,
    pub value_threshold: f32,
    pub near_m: f64,
    pub max_clusters: usize,
    pub stop_m: f64,
    /// Give up on an object after this many steps of approach.
    pub max_steps: u32,
}

impl Default for ApproachConfig {
    fn default() -> Self {
        ApproachConfig { detection_threshold: 0.8, value_threshold: 0.8, near_m: 1.0, max_clusters: 3, stop_m: 0.8, max_steps: 80 }
    }
}

/// Back-projected object points in the map frame (subsampled to at most `max_points`).
pub fn backproject(frame: &Frame, cam: &CameraSpec, pose: &Pose2, mask: &Mask, max_points: usize) -> Vec<(f64, f64)> {
    let (w, h) = (frame.width as usize, frame.height as usize);
    let f = cam.focal();
    let (cx, cy) = (cam.cx(), cam.cy());
    let (s, c) = (sin(pose.yaw), cos(pose.yaw));
    let n = mask.count().max(1);
    let stride = n.div_ceil(max_points.max(1));
    let mut out = Vec::new();
    let mut k = 0usize;
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            if mask.bits.get(i).copied().unwrap_or(0) == 0 {
                continue;
            }
            k += 1;
            if !(k - 1).is_multiple_of(stride) {
                continue;
            }
            let d = frame.depth[i] as f64;
            if d <= 0.0 || d >= cam.max_depth - 1e-3 {
                continue;
            }
            let _ = cy;
            let lat = (cx - (u as f64 + 0.5)) / f * d;
            out.push((pose.x + c * d - s * lat, pose.y + s * d + c * lat));
        }
    }
    out
}

/// A box as a mask, for the FBE baseline (no segmenter): its central half.
pub fn box_mask(width: u32, height: u32, bbox: [f32; 4]) -> Mask {
    let (w, h) = (width as usize, height as usize);
    let mut bits = vec![0u8; w * h];
    let (bw, bh) = (bbox[2] - bbox[0], bbox[3] - bbox[1]);
    let u0 = (bbox[0] + bw * 0.25).max(0.0) as usize;
    let u1 = ((bbox[2] - bw * 0.25).max(0.0) as usize).min(w.saturating_sub(1));
    let v0 = (bbox[1] + bh * 0.25).max(0.0) as usize;
    let v1 = ((bbox[3] - bh * 0.25).max(0.0) as usize).min(h.saturating_sub(1));
    for v in v0..=v1.max(v0).min(h.saturating_sub(1)) {
        for u in u0..=u1.max(u0).min(w.saturating_sub(1)) {
            bits[v * w + u] = 1;
        }
    }
    Mask { width, height, bits }
}

/// Deterministic k-means on 2-D points: farthest-point initialisation from the first
/// point, `iters` Lloyd iterations, ties broken by index. Returns the centres.
pub fn kmeans(points: &[(f64, f64)], k: usize, iters: usize) -> Vec<(f64, f64)> {
    if points.is_empty() || k == 0 {
        return Vec::new();
    }
    let k = k.min(points.len());
    let d2 = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0) * (a.0 - b.0) + (a.1 - b.1) * (a.1 - b.1);
    let mut centres = vec![points[0]];
    while centres.len() < k {
        let (mut best, mut best_d) = (0usize, -1.0f64);
        for (i, &p) in points.iter().enumerate() {
            let d = centres.iter().map(|&c| d2(p, c)).fold(f64::INFINITY, f64::min);
            if d > best_d {
                best = i;
                best_d = d;
            }
        }
        if best_d <= 0.0 {
            break;
        }
        centres.push(points[best]);
    }
    let mut assign = vec![0usize; points.len()];
    for _ in 0..iters {
        for (i, &p) in points.iter().enumerate() {
            let mut b = 0;
            for (c, &cc) in centres.iter().enumerate() {
                if d2(p, cc) < d2(p, centres[b]) {
                    b = c;
                }
            }
            assign[i] = b;
        }
        let mut sum = vec![(0.0, 0.0, 0usize); centres.len()];
        for (i, &p) in points.iter().enumerate() {
            let s = &mut sum[assign[i]];
            s.0 += p.0;
            s.1 += p.1;
            s.2 += 1;
        }
        for (c, s) in centres.iter_mut().zip(&sum) {
            if s.2 > 0 {
                *c = (s.0 / s.2 as f64, s.1 / s.2 as f64);
            }
        }
    }
    centres
}

/// Supplementary waypoints near the object (see the module doc). `used_values` tells
/// whether the value threshold selected the cells (false: the fallback was used).
pub fn waypoints(points: &[(f64, f64)], map: &ObstacleMap, values: &ValueMap, cfg: &ApproachConfig) -> (Vec<(f64, f64)>, bool) {
    let geo: MapGeometry = map.geo;
    if points.is_empty() {
        return (Vec::new(), false);
    }
    let (mut x0, mut y0, mut x1, mut y1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    for &(x, y) in points {
        x0 = x0.min(x);
        y0 = y0.min(y);
        x1 = x1.max(x);
        y1 = y1.max(y);
    }
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let r = ((x1 - x0).max(y1 - y0)) / 2.0 + cfg.near_m;
    let rect = geo.rect_around(cx, cy, r);
    let near2 = cfg.near_m * cfg.near_m;
    let mut valued = Vec::new();
    let mut near = Vec::new();
    for j in rect.j0..=rect.j1 {
        for i in rect.i0..=rect.i1 {
            let idx = j * geo.size + i;
            if !map.is_navigable(idx) {
                continue;
            }
            let (x, y) = geo.center_ij(i, j);
            if !points.iter().any(|&(px, py)| (px - x) * (px - x) + (py - y) * (py - y) <= near2) {
                continue;
            }
            near.push((x, y));
            if values.value(idx) > cfg.value_threshold {
                valued.push((x, y));
            }
        }
    }
    let (cands, used) = if valued.is_empty() { (near, false) } else { (valued, true) };
    let centres = kmeans(&cands, cfg.max_clusters, 10);
    // Snap each centre to its nearest candidate (navigable by construction).
    let snapped = centres
        .into_iter()
        .filter_map(|c| {
            cands.iter().copied().min_by(|a, b| {
                let da = (a.0 - c.0) * (a.0 - c.0) + (a.1 - c.1) * (a.1 - c.1);
                let db = (b.0 - c.0) * (b.0 - c.0) + (b.1 - c.1) * (b.1 - c.1);
                da.total_cmp(&db)
            })
        })
        .collect();
    (snapped, used)
}

/// Distance from a point to the nearest object point.
pub fn distance_to(points: &[(f64, f64)], x: f64, y: f64) -> f64 {
    points.iter().map(|&(px, py)| ((px - x) * (px - x) + (py - y) * (py - y)).sqrt()).fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kmeans_finds_three_blobs() {
        let mut pts = Vec::new();
        for (cx, cy) in [(0.0, 0.0), (5.0, 0.0), (0.0, 5.0)] {
            for k in 0..9 {
                pts.push((cx + (k % 3) as f64 * 0.1 - 0.1, cy + (k / 3) as f64 * 0.1 - 0.1));
            }
        }
        let mut c = kmeans(&pts, 3, 10);
        c.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        let want = [(0.0, 0.0), (0.0, 5.0), (5.0, 0.0)];
        for (got, w) in c.iter().zip(want) {
            assert!((got.0 - w.0).abs() < 1e-9 && (got.1 - w.1).abs() < 1e-9, "{got:?} vs {w:?}");
        }
        assert_eq!(kmeans(&pts[..2], 3, 10).len(), 2);
        assert!(kmeans(&[], 3, 10).is_empty());
    }
}
