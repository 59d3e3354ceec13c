//! The point navigator: from the agent's pose and a goal point to one discrete action.
//!
//! The geometric navigator (the default; the paper uses a learned VER PointNav policy,
//! which plugs in behind the same [`PointNavigator`] trait) replans every step: Dijkstra
//! from the agent's cell over the obstacle map, restricted to the known area grown by a
//! margin, with integer costs (5 straight, 7 diagonal — √2 to 1 %), a penalty for cells in
//! the inflated margin (the agent may start inside it, and narrow doorways pass through
//! it) and obstacles impassable. Unexplored cells are passable (optimistic planning; what
//! is hidden is seen before it is reached). The path is followed by aiming at the path
//! point `lookahead_m` ahead: turn 30° toward it when the heading error exceeds half a
//! turn, otherwise move forward.
//!
//! Dial's bucket queue keeps planning O(cells in the region) with no floating point and no
//! heap; a generation stamp avoids clearing the distance array between plans.

use crate::core::action::Action;
use crate::core::grid::CellRect;
use crate::core::obstacle_map::ObstacleMap;
use crate::math::{atan2, deg, wrap_angle, Pose2};
use serde::{Deserialize, Serialize};

const STRAIGHT: u32 = 5;
const DIAGONAL: u32 = 7;
const INFLATED_PENALTY: u32 = 30;
const BUCKETS: usize = 64;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NavigatorConfig {
    pub lookahead_m: f64,
    /// The goal counts as reached within this distance.
    pub goal_tolerance_m: f64,
    /// Cells of unexplored margin around the known area the planner may use.
    pub margin_cells: usize,
}

impl Default for NavigatorConfig {
    fn default() -> Self {
        NavigatorConfig { lookahead_m: 0.5, goal_tolerance_m: 0.25, margin_cells: 12 }
    }
}

pub struct Planner {
    dist: Vec<u32>,
    stamp: Vec<u32>,
    gen: u32,
    buckets: Vec<Vec<u32>>,
    pub region: Option<CellRect>,
    pub start: Option<usize>,
    path: Vec<u32>,
    targets: Vec<u32>,
}

impl Planner {
    pub fn new(cells: usize) -> Self {
        Planner {
            dist: vec![0; cells],
            stamp: vec![0; cells],
            gen: 0,
            buckets: vec![Vec::new(); BUCKETS],
            region: None,
            start: None,
            path: Vec::new(),
            targets: Vec::new(),
        }
    }

    /// Distances from `start` over the known area + margin. With `targets`, the search
    /// stops once every target cell is settled (their costs and paths are then exact;
    /// other cells may hold tentative costs); without, it covers the whole region.
    pub fn plan(&mut self, map: &ObstacleMap, start: usize, margin: usize, targets: &[u32]) {
        self.targets.clear();
        self.targets.extend_from_slice(targets);
        self.targets.sort_unstable();
        self.targets.dedup();
        let mut remaining = self.targets.len();
        let n = map.geo.size;
        self.gen = self.gen.wrapping_add(1);
        if self.gen == 0 {
            self.stamp.iter_mut().for_each(|s| *s = 0);
            self.gen = 1;
        }
        let (si, sj) = (start % n, start / n);
        let base = map.known.unwrap_or(CellRect { i0: si, j0: sj, i1: si, j1: sj });
        let region = base.union(&CellRect { i0: si, j0: sj, i1: si, j1: sj }).grow(margin, n);
        self.region = Some(region);
        self.start = Some(start);
        for b in &mut self.buckets {
            b.clear();
        }
        self.dist[start] = 0;
        self.stamp[start] = self.gen;
        self.buckets[0].push(start as u32);
        let mut pending = 1usize;
        let mut d = 0u32;
        while pending > 0 {
            let slot = d as usize % BUCKETS;
            while let Some(c) = self.buckets[slot].pop() {
                pending -= 1;
                let c = c as usize;
                if self.dist[c] != d {
                    continue;
                }
                if remaining > 0 && self.targets.binary_search(&(c as u32)).is_ok() {
                    remaining -= 1;
                    if remaining == 0 {
                        return;
                    }
                }
                let (ci, cj) = (c % n, c / n);
                for (di, dj, w) in [
                    (1i64, 0i64, STRAIGHT),
                    (-1, 0, STRAIGHT),
                    (0, 1, STRAIGHT),
                    (0, -1, STRAIGHT),
                    (1, 1, DIAGONAL),
                    (1, -1, DIAGONAL),
                    (-1, 1, DIAGONAL),
                    (-1, -1, DIAGONAL),
                ] {
                    let (ni, nj) = (ci as i64 + di, cj as i64 + dj);
                    if ni < region.i0 as i64 || nj < region.j0 as i64 || ni > region.i1 as i64 || nj > region.j1 as i64 {
                        continue;
                    }
                    let k = nj as usize * n + ni as usize;
                    if map.is_obstacle(k) {
                        continue;
                    }
                    if di != 0 && dj != 0 && (map.is_obstacle(cj * n + ni as usize) || map.is_obstacle(nj as usize * n + ci)) {
                        continue;
                    }
                    let cost = w + if map.is_inflated(k) { INFLATED_PENALTY } else { 0 };
                    let nd = d + cost;
                    if self.stamp[k] != self.gen || nd < self.dist[k] {
                        self.stamp[k] = self.gen;
                        self.dist[k] = nd;
                        self.buckets[nd as usize % BUCKETS].push(k as u32);
                        pending += 1;
                    }
                }
            }
            d += 1;
        }
    }

    /// Planned cost to a cell, in metres-equivalent (cost units / 5 × cell size).
    pub fn cost_m(&self, idx: usize, cell_m: f64) -> Option<f64> {
        (self.stamp[idx] == self.gen).then(|| self.dist[idx] as f64 / STRAIGHT as f64 * cell_m)
    }

    /// The path from the start to `goal` (start first), by steepest descent of the
    /// distance field; empty when unreachable.
    pub fn path_to(&mut self, map: &ObstacleMap, goal: usize) -> &[u32] {
        self.path.clear();
        if self.stamp[goal] != self.gen {
            return &self.path;
        }
        let n = map.geo.size;
        let mut c = goal;
        self.path.push(c as u32);
        while self.dist[c] > 0 {
            let (ci, cj) = ((c % n) as i64, (c / n) as i64);
            let mut best = c;
            for dj in -1..=1i64 {
                for di in -1..=1i64 {
                    let (ni, nj) = (ci + di, cj + dj);
                    if ni < 0 || nj < 0 || ni >= n as i64 || nj >= n as i64 {
                        continue;
                    }
                    let k = nj as usize * n + ni as usize;
                    if self.stamp[k] == self.gen && (self.dist[k], k) < (self.dist[best], best) {
                        best = k;
                    }
                }
            }
            if best == c {
                break;
            }
            c = best;
            self.path.push(c as u32);
        }
        self.path.reverse();
        &self.path
    }
}

/// What a point navigator decided.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum NavOutcome {
    Act { action: Action },
    Reached,
    Unreachable,
}

/// The navigator boundary: the geometric planner here, a learned PointNav policy (VER,
/// `--pointnav onnx:PATH`) in the live-models issue.
pub trait PointNavigator {
    fn step(&mut self, map: &ObstacleMap, planner: &mut Planner, pose: &Pose2, goal: (f64, f64)) -> NavOutcome;
}

#[derive(Debug, Clone, Default)]
pub struct GeometricNavigator {
    pub cfg: NavigatorConfig,
}

impl PointNavigator for GeometricNavigator {
    fn step(&mut self, map: &ObstacleMap, planner: &mut Planner, pose: &Pose2, goal: (f64, f64)) -> NavOutcome {
        let geo = map.geo;
        let gd = ((goal.0 - pose.x) * (goal.0 - pose.x) + (goal.1 - pose.y) * (goal.1 - pose.y)).sqrt();
        if gd <= self.cfg.goal_tolerance_m {
            return NavOutcome::Reached;
        }
        let Some(goal_cell) = geo.cell(goal.0, goal.1) else {
            return NavOutcome::Unreachable;
        };
        let path = planner.path_to(map, goal_cell);
        if path.is_empty() {
            return NavOutcome::Unreachable;
        }
        // Aim at the farthest path point within the lookahead that is in clear line of
        // sight (the straight segment stays out of the inflated margin), so the agent
        // never cuts a corner into a door jamb; else at the next path cell.
        let mut aim = None;
        let mut first = None;
        for &c in path.iter().skip(1) {
            let (x, y) = geo.center(c as usize);
            let d = ((x - pose.x) * (x - pose.x) + (y - pose.y) * (y - pose.y)).sqrt();
            if first.is_none() && d > geo.cell_m * 0.5 {
                first = Some((x, y));
            }
            if d > self.cfg.lookahead_m {
                break;
            }
            if clear_line(map, (pose.x, pose.y), (x, y)) {
                aim = Some((x, y));
            }
        }
        let aim = aim.or(first).unwrap_or(goal);
        let heading = atan2(aim.1 - pose.y, aim.0 - pose.x);
        let err = wrap_angle(heading - pose.yaw);
        let half_turn = deg(15.0) + 1e-6;
        let action = if err > half_turn {
            Action::TurnLeft
        } else if err < -half_turn {
            Action::TurnRight
        } else {
            Action::MoveForward
        };
        NavOutcome::Act { action }
    }
}

/// True when the segment a→b crosses no obstacle and no inflated cell, ignoring the
/// cells within the agent's radius of `a` (where the agent already stands).
pub fn clear_line(map: &ObstacleMap, a: (f64, f64), b: (f64, f64)) -> bool {
    let geo = map.geo;
    let len = ((b.0 - a.0) * (b.0 - a.0) + (b.1 - a.1) * (b.1 - a.1)).sqrt();
    let n = (len / (geo.cell_m * 0.5)).ceil() as usize;
    let skip = map.cfg.agent_radius;
    for k in 0..=n {
        let t = if n == 0 { 1.0 } else { k as f64 / n as f64 };
        if t * len < skip {
            continue;
        }
        let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
        match geo.cell(x, y) {
            Some(i) if map.is_navigable(i) => {}
            _ => return false,
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::grid::{ChangeLog, MapGeometry};
    use crate::core::obstacle_map::ObstacleConfig;

    #[test]
    fn plans_around_a_wall() {
        let geo = MapGeometry { size: 120, cell_m: 0.05 };
        let mut m = ObstacleMap::new(geo, ObstacleConfig::default());
        let mut log = ChangeLog::default();
        m.mark_free_disc(0.0, 0.0, 2.5, &mut log);
        // A wall at x = 1 m from y = −2 to 1.5 m.
        for k in 0..70 {
            m.add_obstacle(geo.cell(1.0, -2.0 + k as f64 * 0.05).unwrap(), &mut log);
        }
        let mut p = Planner::new(geo.cells());
        let start = geo.cell(0.0, 0.0).unwrap();
        p.plan(&m, start, 5, &[]);
        let goal = geo.cell(2.0, 0.0).unwrap();
        let direct = 2.0;
        let cost = p.cost_m(goal, geo.cell_m).unwrap();
        assert!(cost > direct + 1.5, "cost {cost} should go around the wall");
        let path = p.path_to(&m, goal).to_vec();
        assert_eq!(path[0] as usize, start);
        assert_eq!(*path.last().unwrap() as usize, goal);
        assert!(path.iter().all(|&c| !m.is_obstacle(c as usize)));
        // The first move heads left (+y), around the wall's open end.
        let mut nav = GeometricNavigator::default();
        let out = nav.step(&m, &mut p, &Pose2::new(0.0, 0.0, 0.0), (2.0, 0.0));
        assert_eq!(out, NavOutcome::Act { action: Action::TurnLeft });
    }
}
