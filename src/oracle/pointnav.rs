//! The PointNav policy boundary: the paper's VER navigator, a learned policy that maps a
//! depth image, the goal in polar coordinates and its own recurrent state to one action.
//!
//! The policy is stateless across calls: the agent holds the recurrent state and passes it
//! in; the answer returns the next one. So a recorded answer carries everything the next
//! request needs, and replay never runs the network. The geometric navigator
//! ([`crate::core::navigator`]) stays the default; this one is used with
//! `--pointnav onnx:PATH`.

use crate::oracle::frame::Frame;
use crate::oracle::OracleError;
use crate::task::action::Action;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// What the policy sees at one step (Habitat's `pointgoal_with_gps_compass` convention).
#[derive(Debug, Clone)]
pub struct PointNavRequest<'a> {
    pub frame: &'a Arc<Frame>,
    /// Distance to the goal, metres.
    pub rho: f32,
    /// Angle to the goal from the heading, radians, positive to the left.
    pub theta: f32,
    /// The recurrent state from the last answer; empty right after a reset (the policy's
    /// zero state).
    pub hidden: &'a [f32],
    /// The previous action; `Stop` (Habitat's 0) right after a reset.
    pub prev_action: Action,
    /// False right after a reset (the policy's episode mask).
    pub not_done: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointNavAnswer {
    pub action: Action,
    /// Logits in Habitat's order: stop, move_forward, turn_left, turn_right.
    pub logits: Vec<f32>,
    pub hidden: Vec<f32>,
}

pub trait PointNavPolicy: Send {
    fn id(&self) -> &str;
    fn act(&mut self, req: &PointNavRequest<'_>) -> Result<PointNavAnswer, OracleError>;
    /// See [`crate::oracle::vlm::Vlm::is_simulated`].
    fn is_simulated(&self) -> bool {
        false
    }
}

/// Habitat's action order for a policy's logits.
pub const HABITAT_ACTIONS: [Action; 4] = [Action::Stop, Action::MoveForward, Action::TurnLeft, Action::TurnRight];

/// The deterministic choice: the highest logit, ties → the earlier action.
pub fn argmax_action(logits: &[f32]) -> Option<Action> {
    if logits.len() != HABITAT_ACTIONS.len() || logits.iter().any(|l| l.is_nan()) {
        return None;
    }
    let best = logits.iter().enumerate().fold(0, |b, (i, &v)| if v > logits[b] { i } else { b });
    Some(HABITAT_ACTIONS[best])
}

/// sha256 of a recurrent state (f32 little-endian): the state part of a request key.
pub fn hidden_sha256_hex(h: &[f32]) -> String {
    let bytes: Vec<u8> = h.iter().flat_map(|v| v.to_le_bytes()).collect();
    crate::math::sha256_hex(&bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn argmax_in_habitat_order() {
        assert_eq!(argmax_action(&[0.0, 1.0, 0.5, 0.2]), Some(Action::MoveForward));
        assert_eq!(argmax_action(&[2.0, 1.0, 0.5, 0.2]), Some(Action::Stop));
        assert_eq!(argmax_action(&[0.0, 0.0, 3.0, 3.0]), Some(Action::TurnLeft));
        assert_eq!(argmax_action(&[0.0, 1.0]), None);
        assert_eq!(argmax_action(&[0.0, f32::NAN, 0.0, 0.0]), None);
    }
}
