//! Recording: wrappers around live implementations of the oracle traits that write
//! everything crossing the boundary into the episode's trace.
//!
//! Latency is measured here, at the edge (never in the agent core), and stored beside the
//! hashed data; simulated oracles record 0, so their recordings are byte-identical. A write failure does not interrupt the episode's decisions; it is kept and
//! reported when the episode ends, and the trace then has no `complete` footer.

use crate::math::Pose2;
use crate::oracle::detector::{Detection, Detector};
use crate::oracle::env::{CameraSpec, Env, EnvError, EpisodeMeasures, Frame, Observation};
use crate::oracle::pointnav::{PointNavAnswer, PointNavPolicy, PointNavRequest};
use crate::oracle::segmenter::{Mask, Segmenter};
use crate::oracle::vlm::{Vlm, VlmError, VlmReply, VlmRequest};
use crate::oracle::OracleError;
use crate::task::action::Action;
use crate::trace::key::{detector_fields, key_of, pointnav_fields, segmenter_fields, vlm_fields};
use crate::trace::schema::OracleMsg;
use crate::trace::writer::TraceWriter;
use crate::trace::TraceError;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Arc;
use std::sync::Mutex;
use std::time::Instant;

/// The shared recording state of one episode.
pub struct Recorder {
    writer: Mutex<TraceWriter>,
    /// The step the environment is at (set by [`RecordingEnv`]).
    step: AtomicU32,
    error: Mutex<Option<TraceError>>,
}

impl Recorder {
    pub fn new(writer: TraceWriter) -> Self {
        Recorder { writer: Mutex::new(writer), step: AtomicU32::new(0), error: Mutex::new(None) }
    }

    pub fn step(&self) -> u32 {
        self.step.load(Ordering::Relaxed)
    }

    pub fn set_step(&self, s: u32) {
        self.step.store(s, Ordering::Relaxed)
    }

    /// Runs a write; the first failure is kept for the end of the episode.
    pub fn write(&self, f: impl FnOnce(&mut TraceWriter) -> Result<(), TraceError>) {
        let mut err = self.error.lock().unwrap_or_else(|p| p.into_inner());
        if err.is_some() {
            return;
        }
        let mut w = self.writer.lock().unwrap_or_else(|p| p.into_inner());
        if let Err(e) = f(&mut w) {
            *err = Some(e);
        }
    }

    fn exchange(&self, oracle: &str, fields: serde_json::Value, response: Result<(&str, Vec<u8>), String>, latency_us: u64) {
        let step = self.step();
        self.write(|w| {
            let (resp, error) = match response {
                Ok((kind, bytes)) => (Some(w.blob(step, kind, bytes)?), None),
                Err(e) => (None, Some(e)),
            };
            w.oracle(&OracleMsg { step, oracle: oracle.into(), key: key_of(&fields), request: fields, response: resp, error, latency_us })
        });
    }

    /// Runs one live call of a msgpack-answering oracle (detector, segmenter, PointNav
    /// policy), timed unless `simulated`, and records its request fields and answer (or
    /// failure) under blob kind `kind`.
    fn call<T: serde::Serialize>(
        &self,
        oracle: &str,
        kind: &str,
        simulated: bool,
        fields: serde_json::Value,
        call: impl FnOnce() -> Result<T, OracleError>,
    ) -> Result<T, OracleError> {
        let t = Instant::now();
        let r = call();
        let us = if simulated { 0 } else { t.elapsed().as_micros() as u64 };
        let resp = match &r {
            Ok(v) => Ok((kind, rmp_serde::to_vec_named(v).unwrap_or_default())),
            Err(e) => Err(e.to_string()),
        };
        self.exchange(oracle, fields, resp, us);
        r
    }

    pub fn into_writer(self) -> (TraceWriter, Option<TraceError>) {
        (self.writer.into_inner().unwrap_or_else(|p| p.into_inner()), self.error.into_inner().unwrap_or_else(|p| p.into_inner()))
    }
}

pub struct RecordingEnv<'r, E: Env> {
    pub inner: E,
    pub rec: &'r Recorder,
}

impl<E: Env> Env for RecordingEnv<'_, E> {
    fn camera(&self) -> CameraSpec {
        self.inner.camera()
    }
    fn reset(&mut self) -> Result<Observation, EnvError> {
        let obs = self.inner.reset()?;
        self.rec.set_step(obs.step);
        self.rec.write(|w| w.observation(&obs));
        Ok(obs)
    }
    fn step(&mut self, action: Action) -> Result<Observation, EnvError> {
        let step = self.rec.step();
        self.rec.write(|w| w.action(step, action));
        let obs = self.inner.step(action)?;
        self.rec.set_step(obs.step);
        self.rec.write(|w| w.observation(&obs));
        Ok(obs)
    }
    fn measures(&self) -> EpisodeMeasures {
        self.inner.measures()
    }
    fn true_pose(&self) -> Pose2 {
        self.inner.true_pose()
    }
}

pub struct RecordingVlm<'r, 'v> {
    pub inner: &'v mut dyn Vlm,
    pub rec: &'r Recorder,
}

impl Vlm for RecordingVlm<'_, '_> {
    fn model(&self) -> &str {
        self.inner.model()
    }
    fn query(&mut self, req: &VlmRequest) -> Result<VlmReply, VlmError> {
        let t = Instant::now();
        let r = self.inner.query(req);
        let us = if self.inner.is_simulated() { 0 } else { t.elapsed().as_micros() as u64 };
        let resp = match &r {
            Ok(reply) => Ok(("vlm_reply_utf8", reply.text.clone().into_bytes())),
            Err(e) => Err(e.to_string()),
        };
        self.rec.exchange("vlm", vlm_fields(req), resp, us);
        r
    }
}

pub struct RecordingDetector<'r, 'd> {
    pub inner: &'d mut dyn Detector,
    pub rec: &'r Recorder,
}

impl Detector for RecordingDetector<'_, '_> {
    fn id(&self) -> &str {
        self.inner.id()
    }
    fn detect(&mut self, frame: &Arc<Frame>) -> Result<Vec<Detection>, OracleError> {
        let fields = detector_fields(self.inner.id(), frame);
        self.rec.call("detector", "detections_msgpack", self.inner.is_simulated(), fields, || self.inner.detect(frame))
    }
}

pub struct RecordingSegmenter<'r, 's> {
    pub inner: &'s mut dyn Segmenter,
    pub rec: &'r Recorder,
}

impl Segmenter for RecordingSegmenter<'_, '_> {
    fn id(&self) -> &str {
        self.inner.id()
    }
    fn segment(&mut self, frame: &Arc<Frame>, bbox: [f32; 4]) -> Result<Mask, OracleError> {
        let fields = segmenter_fields(self.inner.id(), frame, bbox);
        self.rec.call("segmenter", "mask_msgpack", self.inner.is_simulated(), fields, || self.inner.segment(frame, bbox))
    }
}

pub struct RecordingPointNav<'r, 'p> {
    pub inner: &'p mut dyn PointNavPolicy,
    pub rec: &'r Recorder,
}

impl PointNavPolicy for RecordingPointNav<'_, '_> {
    fn id(&self) -> &str {
        self.inner.id()
    }
    fn act(&mut self, req: &PointNavRequest<'_>) -> Result<PointNavAnswer, OracleError> {
        let fields = pointnav_fields(self.inner.id(), req);
        self.rec.call("pointnav", "pointnav_msgpack", self.inner.is_simulated(), fields, || self.inner.act(req))
    }
}
