//! The protocol's messages (docs/env-protocol.md is their reference). Requests carry an
//! `op`, replies a `type`; every field is named, so both sides can add optional fields.

use crate::oracle::env::{CameraSpec, EpisodeMeasures};
use crate::task::{Action, Category};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The protocol version both sides must speak.
pub const PROTOCOL_VERSION: u32 = 1;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum Request {
    Hello { protocol: u32 },
    Episodes,
    Reset { episode_id: String },
    Step { action: Action },
    Close,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Reply {
    Hello(Hello),
    Episodes {
        episodes: Vec<EpisodeInfo>,
    },
    Observation(Box<ObservationMsg>),
    Bye,
    /// Anything the env could not do, in words.
    Error {
        message: String,
    },
}

/// What the env is, answered once at the start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hello {
    pub protocol: u32,
    /// The env's name and version, as results and traces name it.
    pub name: String,
    pub version: String,
    /// Pinhole camera: resolution, HFOV, height above the floor, depth range (metres).
    pub camera: CameraSpec,
    /// Always "metres": depth crosses as f32 metres, whatever the simulator's native unit.
    pub depth_units: String,
    /// The actions it executes (histnav's names), and their sizes.
    pub actions: Vec<Action>,
    pub forward_step_m: f64,
    pub turn_deg: f64,
    /// The distance its success is judged at, metres.
    pub success_distance_m: f64,
    /// Where the agent's obstacle band lies (metres above the floor), if the env has an
    /// opinion (VLFM uses 0.61–0.88 m for HM3D).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub obstacle_band_m: Option<[f64; 2]>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseMsg {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

/// One of the env's episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeInfo {
    pub id: String,
    pub target: Category,
    pub start: PoseMsg,
    /// ℓ of SPL, if the env knows it.
    #[serde(default)]
    pub geodesic_distance: f64,
    /// Whatever else the env reports (scene, dataset split …), kept as text.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub extra: BTreeMap<String, String>,
}

/// An observation: after `reset` (step 0) and after every `step`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObservationMsg {
    pub step: u32,
    pub width: u32,
    pub height: u32,
    /// Row-major RGB, 3 bytes per pixel.
    #[serde(with = "serde_bytes")]
    pub rgb: Vec<u8>,
    /// Row-major f32 little-endian z-depth in metres (0: a hole).
    #[serde(with = "serde_bytes")]
    pub depth: Vec<u8>,
    /// Pose relative to the episode's start in histnav's frame: x forward at the start, y
    /// left, yaw counter-clockwise, radians.
    pub pose: PoseMsg,
    /// Optional row-major u32 little-endian semantic codes in histnav's encoding
    /// (docs/env-protocol.md), for the simulated oracles; a real simulator sends none.
    #[serde(default, with = "serde_bytes", skip_serializing_if = "Vec::is_empty")]
    pub semantic: Vec<u8>,
    #[serde(default)]
    pub collided: bool,
    /// The episode is over (stop called or the env's step limit).
    #[serde(default)]
    pub done: bool,
    /// Ground truth histnav's metrics are computed from; required when `done`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub measures: Option<EpisodeMeasures>,
    /// The env's own metrics at the end (Habitat's success, spl, distance_to_goal …),
    /// reported in results beside histnav's.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub metrics: BTreeMap<String, f64>,
}
