//! The protocol's messages (docs/env-protocol.md is their reference). Requests carry an
//! `op`, replies a `type`; every field is named, so both sides can add optional fields.

use crate::oracle::env::{CameraSpec, EpisodeMeasures};
use crate::task::{Action, Category};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The protocol version both sides must speak. 2: every request carries a `seq` and its
/// reply echoes it, so a reply is paired with the request it answers.
pub const PROTOCOL_VERSION: u32 = 2;

/// A request as it is sent: numbered within its session (0, 1, 2, …).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Numbered<T> {
    /// The request's number; its reply carries the same (absent: a request of a client
    /// that does not number them, answered without one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seq: Option<u64>,
    #[serde(flatten)]
    pub body: T,
}

/// The `seq` a reply carries, read without decoding the rest.
#[derive(Debug, Deserialize)]
pub struct SeqOf {
    #[serde(default)]
    pub seq: Option<u64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum Request {
    Hello {
        protocol: u32,
    },
    Episodes,
    Reset {
        episode_id: String,
    },
    Step {
        action: Action,
    },
    /// Offers the env a file to write frames into (docs/env-protocol.md, "Frames through
    /// shared memory"); only to an env whose hello says `shared_frames`.
    Frames {
        path: String,
        bytes: u64,
    },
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
    /// The env has mapped the frames file.
    Ready,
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
    /// The env can write frames into a shared file (`frames`) instead of the messages.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub shared_frames: bool,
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

/// An observation as the server writes it and the client reads it: the pixels borrowed
/// (from the frame, or from the received bytes), so a frame is not copied on the way.
/// The same fields, on the wire, as [`ObservationMsg`] with `type: "observation"`.
#[derive(Debug, Serialize, Deserialize)]
pub struct ObservationRef<'a> {
    #[serde(rename = "type")]
    pub kind: std::borrow::Cow<'a, str>,
    pub step: u32,
    pub width: u32,
    pub height: u32,
    #[serde(with = "serde_bytes", borrow)]
    pub rgb: std::borrow::Cow<'a, [u8]>,
    #[serde(with = "serde_bytes", borrow)]
    pub depth: std::borrow::Cow<'a, [u8]>,
    pub pose: PoseMsg,
    #[serde(default, with = "serde_bytes", borrow, skip_serializing_if = "<[u8]>::is_empty")]
    pub semantic: std::borrow::Cow<'a, [u8]>,
    #[serde(default)]
    pub collided: bool,
    #[serde(default)]
    pub done: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub measures: Option<EpisodeMeasures>,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub metrics: BTreeMap<String, f64>,
    /// The pixels lie in the shared frames file, not in this message.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shared: Option<super::shared::SharedFrames>,
    /// The `seq` of the request this answers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seq: Option<u64>,
    /// Optional, with `reset`'s observation: the env's top-down map of the episode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub top_down: Option<crate::oracle::env::TopDown>,
}

impl ObservationRef<'_> {
    /// The owned message. Both structs are destructured and built field by field, with no
    /// `..`: a field added to one and not to the other does not compile, so the borrowed
    /// and the owned observation cannot drift apart on the wire.
    pub fn into_owned(self) -> ObservationMsg {
        let ObservationRef {
            kind: _,
            step,
            width,
            height,
            rgb,
            depth,
            pose,
            semantic,
            collided,
            done,
            measures,
            metrics,
            shared,
            seq: _,
            top_down,
        } = self;
        ObservationMsg {
            step,
            width,
            height,
            rgb: rgb.into_owned(),
            depth: depth.into_owned(),
            pose,
            semantic: semantic.into_owned(),
            collided,
            done,
            measures,
            metrics,
            shared,
            top_down,
        }
    }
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
    /// Set when the pixels lie in the shared frames file (the pixel fields are then empty).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shared: Option<super::shared::SharedFrames>,
    /// Optional, with `reset`'s observation: the env's top-down map of the episode, in the
    /// episode's frame (docs/env-protocol.md), for pictures.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub top_down: Option<crate::oracle::env::TopDown>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::pixels::le_bytes;

    #[test]
    fn a_numbered_request_is_the_request_with_its_seq_beside_it() {
        for req in [Request::Episodes, Request::Reset { episode_id: "e".into() }, Request::Step { action: Action::TurnLeft }] {
            let bytes = rmp_serde::to_vec_named(&Numbered { seq: Some(9), body: req.clone() }).unwrap();
            assert_eq!(rmp_serde::from_slice::<Request>(&bytes).unwrap(), req, "a reader that ignores seq reads the request");
            let back: Numbered<Request> = rmp_serde::from_slice(&bytes).unwrap();
            assert_eq!((back.seq, back.body), (Some(9), req));
        }
        let bytes = rmp_serde::to_vec_named(&Numbered { seq: Some(3), body: Reply::Bye }).unwrap();
        assert_eq!(rmp_serde::from_slice::<SeqOf>(&bytes).unwrap().seq, Some(3));
        assert_eq!(rmp_serde::from_slice::<Reply>(&bytes).unwrap(), Reply::Bye);
    }

    #[test]
    fn the_borrowed_observation_is_the_owned_one_on_the_wire() {
        let depth = [0.5f32, 1.25, 5.0, 0.0];
        let sem = [0u32, 1 << 24, 2 << 24, 7];
        let r = ObservationRef {
            kind: "observation".into(),
            step: 3,
            width: 2,
            height: 2,
            rgb: std::borrow::Cow::Owned((0..12).collect()),
            depth: le_bytes(&depth),
            pose: PoseMsg { x: 1.0, y: -0.5, yaw: 0.25 },
            semantic: le_bytes(&sem),
            collided: true,
            done: false,
            measures: None,
            metrics: Default::default(),
            shared: None,
            seq: Some(4),
            top_down: None,
        };
        let bytes = rmp_serde::to_vec_named(&r).unwrap();
        assert_eq!(rmp_serde::from_slice::<SeqOf>(&bytes).unwrap().seq, Some(4));
        let Reply::Observation(m) = rmp_serde::from_slice::<Reply>(&bytes).unwrap() else { panic!("not an observation") };
        assert_eq!((m.step, m.width, m.height, m.collided), (3, 2, 2, true));
        assert_eq!(m.rgb, (0..12).collect::<Vec<u8>>());
        assert_eq!(m.depth, depth.iter().flat_map(|d| d.to_le_bytes()).collect::<Vec<u8>>());
        assert_eq!(m.semantic, sem.iter().flat_map(|d| d.to_le_bytes()).collect::<Vec<u8>>());
        // And the borrowed reader borrows from the received bytes.
        let back: ObservationRef<'_> = rmp_serde::from_slice(&bytes).unwrap();
        assert!(matches!(back.rgb, std::borrow::Cow::Borrowed(_)));
        assert_eq!(back.depth.as_ref(), m.depth.as_slice());
        // The owned form of the borrowed one is the message the enum decoded.
        assert_eq!(back.into_owned(), *m);
    }
}
