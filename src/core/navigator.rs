//! The point navigator: from the agent's pose and a goal point to one discrete action.
//!
//! The geometric navigator is the default. The paper's learned VER PointNav policy
//! (`--pointnav onnx:PATH`) is an oracle instead ([`crate::oracle::pointnav`]), because its
//! answers must be recorded and replayed; the agent asks it in place of this navigator,
//! and still uses the [`crate::core::planner`] to judge reachability. The geometric
//! navigator replans every step ([`Planner`]) and follows the path by aiming at the path
//! point `lookahead_m` ahead: turn 30° toward it when the heading error exceeds half a
//! turn, otherwise move forward.

use crate::core::obstacle_map::ObstacleMap;
use crate::core::planner::Planner;
use crate::math::{atan2, deg, wrap_angle, Pose2};
use crate::task::Action;
use serde::{Deserialize, Serialize};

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

/// What a point navigator decided.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum NavOutcome {
    Act { action: Action },
    Reached,
    Unreachable,
}

#[derive(Debug, Clone, Default)]
pub struct GeometricNavigator {
    pub cfg: NavigatorConfig,
}

impl GeometricNavigator {
    /// One action toward `goal` along the planner's current plan.
    pub fn step(&mut self, map: &ObstacleMap, planner: &mut Planner, pose: &Pose2, goal: (f64, f64)) -> NavOutcome {
        let geo = map.geo;
        let gd = ((goal.0 - pose.x) * (goal.0 - pose.x) + (goal.1 - pose.y) * (goal.1 - pose.y)).sqrt();
        if gd <= self.cfg.goal_tolerance_m {
            return NavOutcome::Reached;
        }
        let Some(goal_cell) = geo.cell(goal.0, goal.1) else {
            return NavOutcome::Unreachable;
        };
        let path = planner.path_to(goal_cell);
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
        let path = p.path_to(goal).to_vec();
        assert_eq!(path[0] as usize, start);
        assert_eq!(*path.last().unwrap() as usize, goal);
        assert!(path.iter().all(|&c| !m.is_obstacle(c as usize)));
        // The first move heads left (+y), around the wall's open end.
        let mut nav = GeometricNavigator::default();
        let out = nav.step(&m, &mut p, &Pose2::new(0.0, 0.0, 0.0), (2.0, 0.0));
        assert_eq!(out, NavOutcome::Act { action: Action::TurnLeft });
    }
}
