//! Action history, oscillation detection and the fallback (paper §II-C).
//!
//! The last N executed actions (default 10), oldest first, go into every action-score
//! prompt. Oscillation rules, applied to a history oldest first:
//!
//! 1. **Turn alternation**: the last four or more actions alternate `turn_left` /
//!    `turn_right`.
//! 2. **No progress**: the last 10 actions hold no `move_forward` that did not collide
//!    (only applies once 10 actions exist — the initial 360° turn alone is not stagnation;
//!    the agent checks exploration actions only).
//!
//! The fallback is "repeat the last valid non-turn action": the most recent
//! `move_forward` in the whole history that did not collide, or none. It is reported
//! whether or not the history oscillates.
//!
//! The agent adds a third detector, **frontier flip-flop**: when its chosen exploration
//! target changes A → B → A → B (the last four target switches alternate between two
//! frontiers), it applies the same fallback and keeps its current target for a
//! commitment window. See [`FlipFlop`].

use crate::task::action::Action;
use serde::{Deserialize, Serialize};

/// One executed action and whether it collided.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ActionRecord {
    pub action: Action,
    #[serde(default)]
    pub collided: bool,
}

/// Accepts either `"move_forward"` or `{"action": "move_forward", "collided": true}`.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
pub enum ActionRecordInput {
    Bare(Action),
    Full(ActionRecord),
}

impl From<ActionRecordInput> for ActionRecord {
    fn from(i: ActionRecordInput) -> Self {
        match i {
            ActionRecordInput::Bare(action) => ActionRecord { action, collided: false },
            ActionRecordInput::Full(r) => r,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct OscillationCheck {
    pub oscillating: bool,
    pub fallback: Option<Action>,
    pub reason: String,
}

pub const ALTERNATION_WINDOW: usize = 4;
pub const PROGRESS_WINDOW: usize = 10;

/// Which oscillation rule a history meets, with what the reason names.
enum Rule {
    /// The length of the alternating turn run at the end.
    Alternation(usize),
    /// The forward moves (all collided) in the last [`PROGRESS_WINDOW`] actions.
    NoProgress(usize),
}

/// The first of the two oscillation rules that `history` meets.
fn rule(history: &[ActionRecord]) -> Option<Rule> {
    let n = history.len();
    // Rule 1: length of the alternating turn run at the end.
    let mut run = 0;
    for k in (0..n).rev() {
        let a = history[k].action;
        if !a.is_turn() {
            break;
        }
        if run > 0 && history[k + 1].action == a {
            break;
        }
        run += 1;
    }
    if run >= ALTERNATION_WINDOW {
        return Some(Rule::Alternation(run));
    }
    if n >= PROGRESS_WINDOW {
        let window = &history[n - PROGRESS_WINDOW..];
        if !window.iter().any(|r| r.action == Action::MoveForward && !r.collided) {
            return Some(Rule::NoProgress(window.iter().filter(|r| r.action == Action::MoveForward).count()));
        }
    }
    None
}

/// Whether `history` meets an oscillation rule ([`check`]'s verdict without its reason
/// text or fallback: nothing allocated, for counting per step).
pub fn oscillating(history: &[ActionRecord]) -> bool {
    rule(history).is_some()
}

/// Applies the two oscillation rules and finds the fallback.
pub fn check(history: &[ActionRecord]) -> OscillationCheck {
    let fallback = history.iter().rev().find(|r| r.action == Action::MoveForward && !r.collided).map(|r| r.action);
    let (oscillating, reason) = match rule(history) {
        Some(Rule::Alternation(run)) => (true, format!("the last {run} actions alternate turn_left/turn_right")),
        Some(Rule::NoProgress(collided)) => {
            (true, format!("no successful move_forward in the last {PROGRESS_WINDOW} actions ({collided} forward moves collided)"))
        }
        None => (false, "no oscillation".into()),
    };
    OscillationCheck { oscillating, fallback, reason }
}

/// The agent's record of executed actions.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct ActionHistory {
    pub records: Vec<ActionRecord>,
}

impl ActionHistory {
    pub fn push(&mut self, action: Action, collided: bool) {
        self.records.push(ActionRecord { action, collided });
    }
    /// The last `n` actions, oldest first.
    pub fn last(&self, n: usize) -> &[ActionRecord] {
        &self.records[self.records.len().saturating_sub(n)..]
    }
    /// The prompt text for the last `n` actions, oldest first.
    pub fn render(&self, n: usize) -> String {
        let last = self.last(n);
        if last.is_empty() {
            return "none yet".into();
        }
        last.iter().map(|r| r.action.as_str()).collect::<Vec<_>>().join(", ")
    }
}

/// Frontier flip-flop: alternation of the exploration target between two frontiers.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct FlipFlop {
    /// The sequence of distinct consecutive targets chosen.
    switches: Vec<u32>,
}

impl FlipFlop {
    /// Records this step's target; returns true when the last four switches read A, B, A, B.
    pub fn observe(&mut self, target: u32) -> bool {
        if self.switches.last() != Some(&target) {
            self.switches.push(target);
            if self.switches.len() > 8 {
                self.switches.remove(0);
            }
        } else {
            return false;
        }
        let n = self.switches.len();
        n >= 4 && {
            let s = &self.switches[n - 4..];
            s[0] == s[2] && s[1] == s[3] && s[0] != s[1]
        }
    }
    pub fn reset(&mut self) {
        self.switches.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use Action::*;

    fn h(a: &[Action]) -> Vec<ActionRecord> {
        a.iter().map(|&action| ActionRecord { action, collided: false }).collect()
    }

    #[test]
    fn alternating_turns_oscillate() {
        let c = check(&h(&[MoveForward, TurnLeft, TurnRight, TurnLeft, TurnRight]));
        assert!(c.oscillating);
        assert_eq!(c.fallback, Some(MoveForward));
        // Three alternations are not enough.
        assert!(!check(&h(&[MoveForward, TurnRight, TurnLeft, TurnRight])).oscillating);
        // Same-direction turns are a rotation, not an alternation.
        assert!(!check(&h(&[TurnLeft, TurnLeft, TurnLeft, TurnLeft])).oscillating);
    }

    #[test]
    fn no_progress_oscillates() {
        let mut v = h(&[TurnLeft; 9]);
        v.push(ActionRecord { action: MoveForward, collided: true });
        let c = check(&v);
        assert!(c.oscillating && c.reason.contains("1 forward moves collided"));
        assert_eq!(c.fallback, None);
        // Nine actions are too few for the window.
        assert!(!check(&v[1..]).oscillating);
        let mut ok = h(&[MoveForward]);
        ok.extend(h(&[TurnLeft; 10]));
        let c = check(&ok);
        assert!(c.oscillating);
        assert_eq!(c.fallback, Some(MoveForward), "fallback looks through the whole history");
    }

    #[test]
    fn collided_forwards_are_not_fallbacks() {
        let v = vec![
            ActionRecord { action: MoveForward, collided: false },
            ActionRecord { action: TurnLeft, collided: false },
            ActionRecord { action: MoveForward, collided: true },
        ];
        let c = check(&v);
        assert!(!c.oscillating);
        assert_eq!(c.fallback, Some(MoveForward));
        assert_eq!(check(&v[2..]).fallback, None);
    }

    #[test]
    fn flip_flop() {
        let mut f = FlipFlop::default();
        assert!(!f.observe(1));
        assert!(!f.observe(1));
        assert!(!f.observe(2));
        assert!(!f.observe(1));
        assert!(f.observe(2));
        let mut g = FlipFlop::default();
        for t in [1, 2, 3, 1, 2] {
            assert!(!g.observe(t));
        }
    }
}
