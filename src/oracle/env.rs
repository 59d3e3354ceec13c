//! The environment boundary: what the agent observes and what it can do.
//!
//! An [`Env`] yields [`Observation`]s (an RGB-D frame with an optional semantic image, and
//! odometry relative to the episode start) and executes [`Action`]s. Ground-truth episode
//! measures (success, SPL's shortest path, distance to goal) come from the environment,
//! never from the agent. The builtin simulator, a Habitat bridge and a trace replayer all
//! implement this trait; the agent cannot tell them apart.

use crate::math::Pose2;
use crate::oracle::frame::Frame;
use crate::task::action::Action;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// A pinhole RGB-D camera (Habitat HM3D defaults).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraSpec {
    pub width: u32,
    pub height: u32,
    pub hfov_deg: f64,
    /// Camera height above the floor, metres.
    pub height_m: f64,
    pub min_depth: f64,
    pub max_depth: f64,
}

impl Default for CameraSpec {
    fn default() -> Self {
        CameraSpec { width: 640, height: 480, hfov_deg: 79.0, height_m: 0.88, min_depth: 0.5, max_depth: 5.0 }
    }
}

impl CameraSpec {
    pub fn with_resolution(width: u32, height: u32) -> Self {
        CameraSpec { width, height, ..Default::default() }
    }
    /// Focal length in pixels, fx = fy = W / (2 tan(HFOV/2)).
    pub fn focal(&self) -> f64 {
        self.width as f64 / (2.0 * crate::math::tan(crate::math::deg(self.hfov_deg) / 2.0))
    }
    pub fn cx(&self) -> f64 {
        self.width as f64 / 2.0
    }
    pub fn cy(&self) -> f64 {
        self.height as f64 / 2.0
    }
    pub fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }
}

#[derive(Debug, Clone)]
pub struct Observation {
    /// Steps executed so far in the episode (0 after reset).
    pub step: u32,
    pub frame: Arc<Frame>,
    /// Pose relative to the episode start (x forward at the start, y left, yaw CCW).
    pub odometry: Pose2,
}

/// Ground-truth measures of a finished (or running) episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMeasures {
    pub success: bool,
    pub called_stop: bool,
    pub steps: u32,
    pub path_length: f64,
    /// ℓ: geodesic distance from the start to the success region.
    pub geodesic_start: f64,
    /// Geodesic distance from the current position to the success region.
    pub distance_to_goal: f64,
    /// Euclidean distance to the nearest target instance's footprint.
    pub euclidean_to_goal: f64,
    /// When target pixels were first in a frame, by the environment's ground truth
    /// ([`TARGET_SEEN_MIN_SHARE`] of a frame's pixels show an instance of the target):
    /// `Some(Some(step))`, `Some(None)` never, `None` when the environment does not report
    /// it (docs/metrics.md, "Failure causes"). The agent never reads it.
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "reported")]
    pub target_first_seen: Option<Option<u32>>,
}

/// The farthest an env's pose (or its top-down map's origin) may be from the episode's
/// origin, metres: no building is larger.
pub const MAX_POSE_M: f64 = 10_000.0;

/// An env's own top-down map of the episode's world (optional in the protocol): an
/// occupancy grid in the episode's frame — the frame the poses are in — so a picture can
/// draw the world under the agent's map for an env histnav has no house of (Habitat).
/// Cell (i, j) covers x ∈ [origin.x + i·cell_m, +cell_m), y ∈ [origin.y + j·cell_m,
/// +cell_m); row-major by j. The agent never sees it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TopDown {
    pub cell_m: f64,
    pub origin: [f64; 2],
    pub width: u32,
    pub height: u32,
    /// One byte a cell: 0 free, 1 occupied, 255 unknown.
    #[serde(with = "serde_bytes")]
    pub cells: Vec<u8>,
}

impl TopDown {
    /// The largest side of a top-down map, in cells.
    pub const MAX_SIDE: u32 = 2048;

    /// Why this map cannot be drawn, if it cannot.
    pub fn problem(&self) -> Option<String> {
        if !(self.cell_m.is_finite() && (0.01..=1.0).contains(&self.cell_m)) {
            return Some(format!("a cell of {} m (0.01–1 m)", self.cell_m));
        }
        if !(1..=Self::MAX_SIDE).contains(&self.width) || !(1..=Self::MAX_SIDE).contains(&self.height) {
            return Some(format!("{}×{} cells (each side 1–{})", self.width, self.height, Self::MAX_SIDE));
        }
        if self.cells.len() != self.width as usize * self.height as usize {
            return Some(format!("{} cells for {}×{}", self.cells.len(), self.width, self.height));
        }
        if !self.origin.iter().all(|o| o.is_finite() && o.abs() <= MAX_POSE_M) {
            return Some(format!("an origin of {:?} m", self.origin));
        }
        None
    }
}

impl EpisodeMeasures {
    /// The measures of an episode that has no measures of its own yet (an env asked before
    /// its last step, a trace without a footer): `steps` taken, nothing else known —
    /// distances NaN, which [`EpisodeMeasures::problem`] refuses as a result.
    pub fn unfinished(steps: u32) -> Self {
        EpisodeMeasures {
            success: false,
            called_stop: false,
            steps,
            path_length: 0.0,
            geodesic_start: 0.0,
            distance_to_goal: f64::NAN,
            euclidean_to_goal: f64::NAN,
            target_first_seen: None,
        }
    }

    /// Why these measures cannot be a result, if they cannot: every distance finite and
    /// not negative, success only with a stop, the first sighting not after the last step.
    /// A NaN here would be written as `null` and read back as a number by no verb.
    pub fn problem(&self) -> Option<String> {
        for (name, v) in [
            ("path_length", self.path_length),
            ("geodesic_start", self.geodesic_start),
            ("distance_to_goal", self.distance_to_goal),
            ("euclidean_to_goal", self.euclidean_to_goal),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Some(format!(
                    "`{name}` is {v} (a distance is finite and not negative; an env sends its measures with its last observation)"
                ));
            }
        }
        if self.success && !self.called_stop {
            return Some("`success` without `called_stop` (ObjectNav succeeds only by stopping)".into());
        }
        if let Some(Some(seen)) = self.target_first_seen {
            if seen > self.steps {
                return Some(format!("`target_first_seen` {seen} is after the last step {}", self.steps));
            }
        }
        None
    }
}

/// The share of a frame's pixels that must show the target for "the target was seen"
/// (one in a thousand: 19 pixels at 160×120, 307 at 640×480).
pub const TARGET_SEEN_MIN_SHARE: f64 = 0.001;

/// Whether `target_pixels` of a frame of `pixels` count as the target seen.
pub fn target_seen(target_pixels: usize, pixels: usize) -> bool {
    target_pixels > 0 && target_pixels as f64 >= TARGET_SEEN_MIN_SHARE * pixels as f64
}

/// A present field is reported, even when it says `null` (never seen).
fn reported<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<Option<u32>>, D::Error> {
    Option::<u32>::deserialize(d).map(Some)
}

#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error("the episode is over (stop was called or the step limit reached)")]
    EpisodeOver,
    #[error("environment failure: {0}")]
    Failed(String),
    /// Replay: the agent asked the environment for something the trace did not record.
    #[error("{0}")]
    Divergence(Box<crate::oracle::Divergence>),
}

pub trait Env {
    fn camera(&self) -> CameraSpec;
    fn reset(&mut self) -> Result<Observation, EnvError>;
    /// Executes one action. `Stop` ends the episode and returns the last observation.
    fn step(&mut self, action: Action) -> Result<Observation, EnvError>;
    fn measures(&self) -> EpisodeMeasures;
    /// True world pose, for pictures and evaluation only; the agent never sees it.
    fn true_pose(&self) -> Pose2;
    /// The env's own top-down map of the episode, when it sends one (pictures only).
    fn top_down(&self) -> Option<Arc<TopDown>> {
        None
    }
    /// Whether the environment ended the episode itself (its own step limit, which
    /// docs/env-protocol.md allows): the episode then ends as a timeout with its measures.
    fn done(&self) -> bool {
        false
    }
    /// The environment's own metrics at the episode's end (a Habitat bridge's success,
    /// spl, distance_to_goal), reported beside histnav's; none for the builtin world.
    fn env_metrics(&self) -> std::collections::BTreeMap<String, f64> {
        std::collections::BTreeMap::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unfinished_measures_say_the_steps_and_are_no_result() {
        let m = EpisodeMeasures::unfinished(7);
        assert_eq!((m.steps, m.success, m.called_stop, m.target_first_seen), (7, false, false, None));
        assert!(m.problem().is_some_and(|why| why.contains("distance")), "{:?}", m.problem());
    }
}
