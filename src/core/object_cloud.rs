//! VLFM's object point cloud: the `vlfm` policy's memory of where the target is, as
//! VLFM's `ObjectPointCloudMap` keeps it (`vlfm/mapping/object_point_cloud_map.py`,
//! bdaiinstitute/vlfm 584ed56), and the goal its approach drives to.
//!
//! Every frame, each target detection's mask is eroded, back-projected with depth into
//! 3-D points (holes read as the camera's range), filtered to its largest DBSCAN cluster
//! (eps 0.2 m; `open3d_dbscan_filtering`) and added to the cloud — unless its nearest
//! point is within 1 m of the camera (VLFM: "too close to trust"). A detection's points
//! beyond 95 % of the depth range, or all of them when its mask lies at the image's side
//! edge (`too_offset`), are "out of range": they are kept as a group of their own and
//! dropped as a whole once any of them lies within half the range inside the view cone
//! (`update_explored`: a far false positive, now seen up close, is gone). The target is
//! the in-range points when there are any, else all (`get_target_cloud`); the goal is its
//! point nearest the agent, kept unless it moved 0.1 m, or 0.5 m while the agent is more
//! than 2 m away (`get_best_object`). The approach stops within [`STOP_RADIUS_M`] of it
//! (`pointnav_stop_radius` 0.9).
//!
//! Where this differs from VLFM's code, on purpose: VLFM's numbers are for 640×480; the
//! erosion (5 px) and DBSCAN's `min_points` (100) are scaled to the frame (by its width,
//! and by its pixel count); VLFM subsamples a mask to 5000 points at random and gives
//! out-of-range groups random ids — here the subsample is every k-th point in raster
//! order and the ids count up, so the agent stays a pure function of its inputs.
//! Promise: [`dbscan_largest`] is the naive DBSCAN's largest cluster, point for point
//! (a property test pins the grid search to the all-pairs reference).

use crate::math::{atan2, cos, sin, wrap_angle, Pose2};
use crate::oracle::env::CameraSpec;
use crate::oracle::frame::Frame;
use crate::oracle::segmenter::Mask;
use std::collections::BTreeMap;

/// VLFM's `pointnav_stop_radius`: the approach stops this close to the goal point.
pub const STOP_RADIUS_M: f64 = 0.9;
/// DBSCAN's neighbourhood (`open3d_dbscan_filtering`'s `eps`).
pub const DBSCAN_EPS_M: f64 = 0.2;
/// At 640×480: DBSCAN's `min_points` and the mask's erosion (`object_map_erosion_size`).
const MIN_POINTS_AT_640X480: f64 = 100.0;
const EROSION_AT_640: f64 = 5.0;
const MAX_POINTS: usize = 5000;
const TOO_CLOSE_M: f64 = 1.0;
const IN_RANGE_SHARE: f64 = 0.95;
const EXPLORED_RANGE_SHARE: f64 = 0.5;

/// The in-range group (VLFM marks those points 1).
const IN_RANGE: u32 = 0;

#[derive(Debug, Clone, Copy, PartialEq)]
struct CloudPoint {
    p: [f64; 3],
    group: u32,
}

/// The target's point cloud and the goal last given.
#[derive(Debug, Clone, Default)]
pub struct ObjectCloud {
    points: Vec<CloudPoint>,
    groups: u32,
    last_goal: Option<(f64, f64)>,
}

/// The mask eroded by `k` pixels (a 3×3 erosion `k` times: a pixel stays when every pixel
/// within `k` of it, in the image, is in the mask — outside the image counts as in, as
/// OpenCV's default border does).
fn erode(mask: &Mask, k: usize) -> Vec<bool> {
    let (w, h) = (mask.width as usize, mask.height as usize);
    let on = |i: usize| mask.bits.get(i).copied().unwrap_or(0) != 0;
    // Rows first, then columns: the square's minimum is the minimum of the row minima.
    let mut rows = vec![false; w * h];
    for v in 0..h {
        for u in 0..w {
            let (a, b) = (u.saturating_sub(k), (u + k).min(w - 1));
            rows[v * w + u] = (a..=b).all(|x| on(v * w + x));
        }
    }
    let mut out = vec![false; w * h];
    for v in 0..h {
        for u in 0..w {
            let (a, b) = (v.saturating_sub(k), (v + k).min(h - 1));
            out[v * w + u] = (a..=b).all(|y| rows[y * w + u]);
        }
    }
    out
}

/// VLFM's `too_offset`: the mask's bounding box lies wholly in the left third touching the
/// left 5 %, or wholly in the right third touching the right 5 %.
fn too_offset(mask: &Mask) -> bool {
    let w = mask.width as usize;
    let (mut x0, mut x1) = (usize::MAX, 0usize);
    for (i, &b) in mask.bits.iter().enumerate() {
        if b != 0 {
            x0 = x0.min(i % w);
            x1 = x1.max(i % w + 1);
        }
    }
    if x0 == usize::MAX {
        return false;
    }
    let third = w / 3;
    let edge = |share: f64| (share * w as f64) as usize;
    if x1 <= third {
        x0 <= edge(0.05)
    } else if x0 >= 2 * third {
        x1 >= edge(0.95)
    } else {
        false
    }
}

/// The indices of the largest DBSCAN cluster of `points` (ties → the cluster found
/// first), in ascending order; empty when every point is noise. A point is a core point
/// with at least `min_points` points (itself included) within `eps`.
pub fn dbscan_largest(points: &[[f64; 3]], eps: f64, min_points: usize) -> Vec<usize> {
    let cell = |p: &[f64; 3]| [(p[0] / eps).floor() as i64, (p[1] / eps).floor() as i64, (p[2] / eps).floor() as i64];
    let mut grid: BTreeMap<[i64; 3], Vec<usize>> = BTreeMap::new();
    for (i, p) in points.iter().enumerate() {
        grid.entry(cell(p)).or_default().push(i);
    }
    let eps2 = eps * eps;
    let neighbours = |i: usize, out: &mut Vec<usize>| {
        out.clear();
        let c = cell(&points[i]);
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    if let Some(list) = grid.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) {
                        out.extend(list.iter().copied().filter(|&j| dist2(&points[i], &points[j]) <= eps2));
                    }
                }
            }
        }
        // In the grid's order, not sorted: which points a cluster takes does not depend on
        // the order its expansion meets them in (see `clusters_largest`).
    };
    clusters_largest(points.len(), min_points, neighbours)
}

fn dist2(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    (a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) + (a[2] - b[2]) * (a[2] - b[2])
}

/// DBSCAN's labelling in index order with a breadth-first expansion, given each point's
/// neighbours (in any order); the largest cluster's members.
///
/// The order of a neighbour list changes nothing: a cluster is seeded by the first
/// unlabelled core point in index order, and its expansion takes every point it can reach
/// through core points that no earlier cluster holds — a set, whatever order the queue
/// visits it in, since no other cluster grows meanwhile (test
/// `a_clusters_members_do_not_depend_on_the_order_its_neighbours_come_in`). So the grid
/// search need not sort what it finds (sorting was ≈ 19 % of a `vlfm` step).
fn clusters_largest(n: usize, min_points: usize, mut neighbours: impl FnMut(usize, &mut Vec<usize>)) -> Vec<usize> {
    const UNSEEN: u32 = u32::MAX;
    const NOISE: u32 = u32::MAX - 1;
    let mut label = vec![UNSEEN; n];
    let mut sizes: Vec<usize> = Vec::new();
    let (mut nb, mut queue) = (Vec::new(), std::collections::VecDeque::new());
    for i in 0..n {
        if label[i] != UNSEEN {
            continue;
        }
        neighbours(i, &mut nb);
        if nb.len() < min_points {
            label[i] = NOISE;
            continue;
        }
        let c = sizes.len() as u32;
        sizes.push(0);
        label[i] = c;
        queue.extend(nb.iter().copied());
        while let Some(q) = queue.pop_front() {
            if label[q] == NOISE {
                label[q] = c;
            }
            if label[q] != UNSEEN {
                continue;
            }
            label[q] = c;
            neighbours(q, &mut nb);
            if nb.len() >= min_points {
                queue.extend(nb.iter().copied());
            }
        }
    }
    for &l in &label {
        if (l as usize) < sizes.len() {
            sizes[l as usize] += 1;
        }
    }
    let Some(best) = (0..sizes.len()).max_by(|&a, &b| sizes[a].cmp(&sizes[b]).then(b.cmp(&a))) else { return Vec::new() };
    (0..n).filter(|&i| label[i] == best as u32).collect()
}

impl ObjectCloud {
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
    pub fn len(&self) -> usize {
        self.points.len()
    }
    /// The cloud on the floor plan, for pictures.
    pub fn xy(&self) -> Vec<(f64, f64)> {
        self.points.iter().map(|c| (c.p[0], c.p[1])).collect()
    }

    /// Adds one detection's mask seen from `pose` (VLFM's `update_map`).
    pub fn add(&mut self, frame: &Frame, cam: &CameraSpec, pose: &Pose2, mask: &Mask) {
        let (w, h) = (frame.width as usize, frame.height as usize);
        // A mask or depth image of another size than the frame adds nothing (never a panic).
        if mask.bits.len() != w * h || frame.depth.len() != w * h || w == 0 || h == 0 {
            return;
        }
        let erosion = (EROSION_AT_640 * w as f64 / 640.0).round() as usize;
        let min_points = ((MIN_POINTS_AT_640X480 * (w * h) as f64 / (640.0 * 480.0)).round() as usize).max(1);
        let kept = erode(mask, erosion);
        let n = kept.iter().filter(|&&b| b).count();
        let stride = n.div_ceil(MAX_POINTS).max(1);
        let f = cam.focal();
        let (cx, cy) = (cam.cx(), cam.cy());
        let (s, c) = (sin(pose.yaw), cos(pose.yaw));
        // World point and z-depth of every stride-th kept pixel; a hole reads as far.
        let (mut xyz, mut depth): (Vec<[f64; 3]>, Vec<f64>) = (Vec::new(), Vec::new());
        for (k, i) in (0..w * h).filter(|&i| kept[i]).enumerate() {
            if k % stride != 0 {
                continue;
            }
            let (u, v) = ((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
            let d = match frame.depth[i] as f64 {
                d if d > 0.0 => d,
                _ => cam.max_depth,
            };
            let lat = (cx - u) / f * d;
            let up = cam.height_m + (cy - v) / f * d;
            xyz.push([pose.x + c * d - s * lat, pose.y + s * d + c * lat, up]);
            depth.push(d);
        }
        let cluster = dbscan_largest(&xyz, DBSCAN_EPS_M, min_points);
        if cluster.is_empty() {
            return;
        }
        let camera = [pose.x, pose.y, cam.height_m];
        let nearest = cluster.iter().map(|&i| dist2(&xyz[i], &camera)).fold(f64::INFINITY, f64::min);
        if nearest.sqrt() < TOO_CLOSE_M {
            return;
        }
        self.groups += 1;
        let own = self.groups;
        let offset = too_offset(mask);
        for &i in &cluster {
            let in_range = !offset && depth[i] <= cam.max_depth * IN_RANGE_SHARE;
            self.points.push(CloudPoint { p: xyz[i], group: if in_range { IN_RANGE } else { own } });
        }
    }

    /// Drops every out-of-range group with a point inside the view cone within half the
    /// depth range (VLFM's `update_explored`).
    pub fn update_explored(&mut self, cam: &CameraSpec, pose: &Pose2) {
        let range = cam.max_depth * EXPLORED_RANGE_SHARE;
        let half_fov = crate::math::deg(cam.hfov_deg) / 2.0;
        let camera = [pose.x, pose.y, cam.height_m];
        let mut seen: Vec<u32> = self
            .points
            .iter()
            .filter(|c| c.group != IN_RANGE)
            .filter(|c| {
                let angle = wrap_angle(atan2(c.p[1] - pose.y, c.p[0] - pose.x) - pose.yaw);
                dist2(&c.p, &camera).sqrt() <= range && angle.abs() <= half_fov
            })
            .map(|c| c.group)
            .collect();
        if seen.is_empty() {
            return;
        }
        seen.sort_unstable();
        seen.dedup();
        self.points.retain(|c| seen.binary_search(&c.group).is_err());
    }

    /// The goal: the target cloud's point nearest the agent on the floor plan, with VLFM's
    /// hysteresis (`get_best_object`); None with an empty cloud.
    pub fn goal(&mut self, x: f64, y: f64) -> Option<(f64, f64)> {
        let any_in_range = self.points.iter().any(|c| c.group == IN_RANGE);
        let d2 = |p: &[f64; 3]| (p[0] - x) * (p[0] - x) + (p[1] - y) * (p[1] - y);
        let closest = self
            .points
            .iter()
            .filter(|c| !any_in_range || c.group == IN_RANGE)
            .min_by(|a, b| d2(&a.p).total_cmp(&d2(&b.p)))
            .map(|c| (c.p[0], c.p[1]))?;
        let Some(last) = self.last_goal else {
            self.last_goal = Some(closest);
            return Some(closest);
        };
        let moved = ((closest.0 - last.0).powi(2) + (closest.1 - last.1).powi(2)).sqrt();
        let far = ((closest.0 - x).powi(2) + (closest.1 - y).powi(2)).sqrt() > 2.0;
        if moved < 0.1 || (moved < 0.5 && far) {
            return Some(last);
        }
        self.last_goal = Some(closest);
        Some(closest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Every point within `eps` of point `i`, by testing all pairs, in ascending order.
    fn all_pairs(points: &[[f64; 3]], eps: f64, i: usize, out: &mut Vec<usize>) {
        out.clear();
        out.extend((0..points.len()).filter(|&j| dist2(&points[i], &points[j]) <= eps * eps));
    }

    /// The textbook DBSCAN: all pairs, the same labelling order.
    fn naive_largest(points: &[[f64; 3]], eps: f64, min_points: usize) -> Vec<usize> {
        clusters_largest(points.len(), min_points, |i, out: &mut Vec<usize>| all_pairs(points, eps, i, out))
    }

    #[test]
    fn the_grid_dbscan_is_the_all_pairs_dbscan() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for trial in 0..200 {
            let n = rng.random_range(0..300);
            let spread = rng.random_range(0.2..3.0);
            // Blobs and scatter, with negative coordinates (the grid's floor matters).
            let centres: Vec<[f64; 3]> =
                (0..3).map(|_| [rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0), rng.random_range(0.0..1.5)]).collect();
            let points: Vec<[f64; 3]> = (0..n)
                .map(|_| {
                    let c = centres[rng.random_range(0..3)];
                    [
                        c[0] + rng.random_range(-spread..spread) * 0.3,
                        c[1] + rng.random_range(-spread..spread) * 0.3,
                        c[2] + rng.random_range(-0.2..0.2),
                    ]
                })
                .collect();
            let min_points = rng.random_range(1..12);
            assert_eq!(dbscan_largest(&points, 0.2, min_points), naive_largest(&points, 0.2, min_points), "trial {trial}");
        }
    }

    #[test]
    fn a_clusters_members_do_not_depend_on_the_order_its_neighbours_come_in() {
        // The all-pairs neighbours in ascending order, descending, and shuffled afresh at
        // every call: the same largest cluster, point for point, over blobs whose border
        // points lie within reach of two clusters.
        use rand::seq::SliceRandom;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for trial in 0..300 {
            let n = rng.random_range(0..200);
            let points: Vec<[f64; 3]> = (0..n)
                .map(|_| {
                    let c = [rng.random_range(0..3) as f64 * 0.5, 0.0, 0.0];
                    [c[0] + rng.random_range(-0.35..0.35), c[1] + rng.random_range(-0.3..0.3), rng.random_range(0.0..0.2)]
                })
                .collect();
            let min_points = rng.random_range(1..10);
            let ascending = naive_largest(&points, DBSCAN_EPS_M, min_points);
            let descending = clusters_largest(n, min_points, |i, out: &mut Vec<usize>| {
                all_pairs(&points, DBSCAN_EPS_M, i, out);
                out.reverse();
            });
            let mut order = rand_chacha::ChaCha8Rng::seed_from_u64(trial);
            let shuffled = clusters_largest(n, min_points, |i, out: &mut Vec<usize>| {
                all_pairs(&points, DBSCAN_EPS_M, i, out);
                out.shuffle(&mut order);
            });
            assert_eq!(descending, ascending, "trial {trial}");
            assert_eq!(shuffled, ascending, "trial {trial}");
        }
    }

    #[test]
    fn dbscan_keeps_the_largest_blob_and_drops_stray_points() {
        let mut points: Vec<[f64; 3]> = (0..50).map(|k| [1.0 + 0.01 * (k % 10) as f64, 2.0 + 0.01 * (k / 10) as f64, 0.5]).collect();
        points.extend((0..20).map(|k| [4.0 + 0.01 * k as f64, 0.0, 0.5]));
        points.push([9.0, 9.0, 9.0]);
        let kept = dbscan_largest(&points, 0.2, 5);
        assert_eq!(kept, (0..50).collect::<Vec<_>>());
    }

    fn cam() -> CameraSpec {
        CameraSpec::with_resolution(64, 48)
    }

    /// A frame whose box `[u0, v0, u1, v1]` is at depth `d` (elsewhere 5 m), and its mask.
    fn seen(bbox: [usize; 4], d: f32) -> (Frame, Mask) {
        let (w, h) = (64usize, 48usize);
        let mut f = Frame::blank(w as u32, h as u32);
        let mut bits = vec![0u8; w * h];
        for v in 0..h {
            for u in 0..w {
                let inside = (bbox[0]..=bbox[2]).contains(&u) && (bbox[1]..=bbox[3]).contains(&v);
                f.depth[v * w + u] = if inside { d } else { 5.0 };
                bits[v * w + u] = inside as u8;
            }
        }
        (f, Mask { width: w as u32, height: h as u32, bits })
    }

    #[test]
    fn a_detection_within_a_metre_is_not_trusted_and_one_at_three_metres_is_kept() {
        let mut cloud = ObjectCloud::default();
        let (f, m) = seen([24, 20, 40, 30], 0.8);
        cloud.add(&f, &cam(), &Pose2::default(), &m);
        assert!(cloud.is_empty());
        let (f, m) = seen([24, 20, 40, 30], 3.0);
        cloud.add(&f, &cam(), &Pose2::default(), &m);
        assert!(!cloud.is_empty());
        let (x, y) = cloud.goal(0.0, 0.0).unwrap();
        assert!((x - 3.0).abs() < 1e-6 && y.abs() < 0.6, "the goal is on the object's face: {x} {y}");
    }

    #[test]
    fn a_far_detection_is_dropped_once_its_place_is_seen_up_close() {
        let mut cloud = ObjectCloud::default();
        // At the range's edge: out of range (beyond 95 % of 5 m).
        let (f, m) = seen([24, 20, 40, 30], 4.9);
        cloud.add(&f, &cam(), &Pose2::default(), &m);
        assert!(!cloud.is_empty());
        // Still far, or looking away, it stays; facing it from 2 m (within half the
        // range), it goes.
        cloud.update_explored(&cam(), &Pose2::default());
        assert!(!cloud.is_empty(), "still far it stays");
        cloud.update_explored(&cam(), &Pose2 { x: 3.0, y: 0.0, yaw: std::f64::consts::PI });
        assert!(!cloud.is_empty(), "looking away it stays");
        cloud.update_explored(&cam(), &Pose2 { x: 3.0, y: 0.0, yaw: 0.0 });
        assert!(cloud.is_empty(), "seen up close it is gone");
        // An in-range detection is never dropped that way.
        let (f, m) = seen([24, 20, 40, 30], 3.0);
        cloud.add(&f, &cam(), &Pose2::default(), &m);
        cloud.update_explored(&cam(), &Pose2 { x: 1.0, y: 0.0, yaw: 0.0 });
        assert!(!cloud.is_empty());
    }

    #[test]
    fn the_goal_holds_still_for_small_moves_as_vlfms_does() {
        let mut cloud = ObjectCloud::default();
        let (f, m) = seen([24, 20, 40, 30], 3.0);
        cloud.add(&f, &cam(), &Pose2::default(), &m);
        let first = cloud.goal(0.0, 0.0).unwrap();
        // From a little to the side the nearest point moves by less than 0.1 m: the same goal.
        assert_eq!(cloud.goal(0.0, 0.05).unwrap(), first);
        // From well to the side, within 2 m, it moves.
        let moved = cloud.goal(2.0, 1.5).unwrap();
        assert_ne!(moved, first);
    }

    #[test]
    fn a_mask_at_the_image_edge_is_out_of_range_as_a_whole() {
        let (_, m) = seen([0, 10, 12, 30], 3.0);
        assert!(too_offset(&m));
        let (_, m) = seen([50, 10, 63, 30], 3.0);
        assert!(too_offset(&m));
        let (_, m) = seen([20, 10, 40, 30], 3.0);
        assert!(!too_offset(&m));
    }

    #[test]
    fn erosion_removes_the_border_but_not_at_the_image_edge() {
        let (_, m) = seen([10, 10, 20, 20], 3.0);
        let e = erode(&m, 1);
        assert!(!e[10 * 64 + 10] && e[11 * 64 + 11] && e[19 * 64 + 19] && !e[20 * 64 + 20]);
        let (_, m) = seen([0, 0, 5, 5], 3.0);
        assert!(erode(&m, 1)[0], "outside the image counts as in");
    }
}
