//! What the stages keep between steps besides the maps and the history: the approach under
//! way (goal navigation) and the learned PointNav policy's recurrent state. Data only; the
//! stages that use it are `goal` and `learned`.

use crate::task::Action;

/// The approach to a verified detection: its mask's points and centroid, the waypoints
/// toward it and the next one, and the step it started.
pub(super) struct ApproachState {
    pub points: Vec<(f64, f64)>,
    pub centroid: (f64, f64),
    pub waypoints: Vec<(f64, f64)>,
    pub next: usize,
    pub started: u32,
}

/// The learned policy's recurrent state, held here so the policy itself stays stateless
/// (and a recorded answer carries everything the next request needs).
#[derive(Default)]
pub(super) struct LearnedNavState {
    pub hidden: Vec<f32>,
    pub prev: Option<Action>,
    pub goal: Option<(f64, f64)>,
}
