//! Navigation toward a goal point: the geometric navigator over the planner, or with
//! `learned_pointnav` the learned PointNav policy oracle (the paper's VER), whose
//! recurrent state the agent holds so the policy itself stays stateless.

use super::state::LearnedNavState;
use super::{dist2, Agent};
use crate::core::navigator::NavOutcome;
use crate::math::{atan2, wrap_angle};
use crate::oracle::frame::Frame;
use crate::oracle::pointnav::{PointNavPolicy, PointNavRequest};
use crate::oracle::OracleError;
use crate::task::Action;
use std::sync::Arc;

/// A goal this far from the last one starts the policy afresh (VLFM resets VER likewise).
const LEARNED_GOAL_RESET_M: f64 = 0.1;

impl Agent {
    /// One navigator decision toward `goal`: the geometric navigator, or with
    /// `learned_pointnav` the policy oracle. Whether the goal is reached or reachable is
    /// judged on the map either way; a policy's stop counts as reached.
    pub(super) fn navigate(
        &mut self,
        frame: &Arc<Frame>,
        pn: &mut Option<&mut dyn PointNavPolicy>,
        goal: (f64, f64),
    ) -> Result<NavOutcome, OracleError> {
        if !self.cfg.learned_pointnav {
            return Ok(self.navigator.step(&self.map, &mut self.planner, &self.pose, goal));
        }
        let policy = pn
            .as_deref_mut()
            .ok_or_else(|| OracleError::Unavailable("the agent is configured for a learned PointNav policy, but none was given".into()))?;
        let (dx, dy) = (goal.0 - self.pose.x, goal.1 - self.pose.y);
        let rho = (dx * dx + dy * dy).sqrt();
        if rho <= self.cfg.navigator.goal_tolerance_m {
            return Ok(NavOutcome::Reached);
        }
        let reachable = self.map.geo.cell(goal.0, goal.1).is_some_and(|c| self.planner.cost_m(c, self.map.geo.cell_m).is_some());
        if !reachable {
            return Ok(NavOutcome::Unreachable);
        }
        let st = &mut self.learned;
        if st.goal.is_none_or(|g| dist2(g, goal) > LEARNED_GOAL_RESET_M * LEARNED_GOAL_RESET_M) {
            *st = LearnedNavState { goal: Some(goal), ..Default::default() };
        }
        let theta = wrap_angle(atan2(dy, dx) - self.pose.yaw);
        let req = PointNavRequest {
            frame,
            rho: rho as f32,
            theta: theta as f32,
            hidden: &st.hidden,
            prev_action: st.prev.unwrap_or(Action::Stop),
            not_done: st.prev.is_some(),
        };
        let answer = policy.act(&req)?;
        if answer.action == Action::Stop {
            *st = LearnedNavState::default();
            return Ok(NavOutcome::Reached);
        }
        st.hidden = answer.hidden;
        st.prev = Some(answer.action);
        Ok(NavOutcome::Act { action: answer.action })
    }
}
