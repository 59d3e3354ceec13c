//! The oracle middleware: one mechanism for everything that sits between the agent and an
//! oracle — the episode's memo, recording into a trace, replay (and fill) from one.
//!
//! Roles: a [`Layer`] has one hook, [`Layer::around`], which sees every call as a
//! [`Request`] (its canonical key fields and key; the oracle is the `Exchange`'s kind)
//! and decides whether and how to make the inner call. A [`Layered`] adapter implements each oracle trait over any layer, and
//! [`LayeredOracles`] puts a layer around a whole [`Oracles`] bundle, which it lends on as
//! an `Oracles` again — so layers stack (memo over recording over replay over live). An
//! oracle's [`Exchange`] says how its answers are encoded for a trace and how recorded
//! failures and divergences become its own error type.
//!
//! Adding an oracle touches its trait, its request key, its `Exchange` and adapter here,
//! and no layer.

use crate::oracle::detector::{Detection, Detector};
use crate::oracle::frame::Frame;
use crate::oracle::key::{detector_fields, key_of, pointnav_fields, segmenter_fields, vlm_fields};
use crate::oracle::pointnav::{PointNavAnswer, PointNavPolicy, PointNavRequest};
use crate::oracle::segmenter::{Mask, Segmenter};
use crate::oracle::vlm::{Vlm, VlmError, VlmReply, VlmRequest};
use crate::oracle::{Divergence, OracleError, OracleKind, Oracles};
use serde_json::Value;
use std::sync::Arc;

/// One call crossing a layer (its oracle is the layer's [`Exchange::KIND`]).
#[derive(Debug, Clone)]
pub struct Request {
    /// The canonical fields that determine the answer ([`crate::oracle::key`]).
    pub fields: Value,
    /// sha256 of `fields`' canonical encoding.
    pub key: String,
    /// The inner oracle is simulated (answers instantly; recorded latency 0).
    pub simulated: bool,
}

impl Request {
    pub fn new(fields: Value, simulated: bool) -> Self {
        Request { key: key_of(&fields), fields, simulated }
    }
}

/// How one oracle's answers cross a layer: their trace encoding and the errors a layer
/// may have to make in the oracle's own type.
pub trait Exchange {
    const KIND: OracleKind;
    type Answer: Clone + Send + 'static;
    type Error: std::fmt::Display;
    /// The answer as a trace stores it: (blob kind, bytes).
    fn encode(answer: &Self::Answer) -> (&'static str, Vec<u8>);
    /// A recorded answer's payload back as an answer.
    fn decode(bytes: &[u8]) -> Result<Self::Answer, Self::Error>;
    /// The recorded call failed with this message.
    fn recorded_failure(message: String) -> Self::Error;
    /// The trace holds no answer to this request.
    fn diverged(d: Box<Divergence>) -> Self::Error;
}

/// Middleware around oracle calls. `call` makes the inner call; a layer may skip it
/// (answering from elsewhere), time it, or record what it returned.
pub trait Layer: Sync {
    fn around<X: Exchange>(&self, req: &Request, call: impl FnOnce() -> Result<X::Answer, X::Error>) -> Result<X::Answer, X::Error>;
}

/// The VLM's exchange: replies stored as UTF-8 text.
pub enum VlmCalls {}
/// The detector's exchange: detections as msgpack.
pub enum DetectorCalls {}
/// The segmenter's exchange: masks as msgpack.
pub enum SegmenterCalls {}
/// The PointNav policy's exchange: answers as msgpack.
pub enum PointNavCalls {}

impl Exchange for VlmCalls {
    const KIND: OracleKind = OracleKind::Vlm;
    type Answer = VlmReply;
    type Error = VlmError;
    fn encode(answer: &VlmReply) -> (&'static str, Vec<u8>) {
        ("vlm_reply_utf8", answer.text.clone().into_bytes())
    }
    fn decode(bytes: &[u8]) -> Result<VlmReply, VlmError> {
        Ok(VlmReply { text: String::from_utf8_lossy(bytes).into_owned() })
    }
    fn recorded_failure(message: String) -> VlmError {
        VlmError::Recorded(message)
    }
    fn diverged(d: Box<Divergence>) -> VlmError {
        VlmError::Divergence(d)
    }
}

/// The three msgpack-answering oracles share their encoding and error type.
macro_rules! msgpack_exchange {
    ($t:ty, $kind:expr, $answer:ty, $blob:literal) => {
        impl Exchange for $t {
            const KIND: OracleKind = $kind;
            type Answer = $answer;
            type Error = OracleError;
            fn encode(answer: &$answer) -> (&'static str, Vec<u8>) {
                ($blob, rmp_serde::to_vec_named(answer).unwrap_or_default())
            }
            fn decode(bytes: &[u8]) -> Result<$answer, OracleError> {
                rmp_serde::from_slice(bytes)
                    .map_err(|e| OracleError::Failed { oracle: format!("{} (replayed)", Self::KIND), message: e.to_string() })
            }
            fn recorded_failure(message: String) -> OracleError {
                OracleError::Failed { oracle: format!("{} (recorded)", Self::KIND), message }
            }
            fn diverged(d: Box<Divergence>) -> OracleError {
                OracleError::Divergence(d)
            }
        }
    };
}

msgpack_exchange!(DetectorCalls, OracleKind::Detector, Vec<Detection>, "detections_msgpack");
msgpack_exchange!(SegmenterCalls, OracleKind::Segmenter, Mask, "mask_msgpack");
msgpack_exchange!(PointNavCalls, OracleKind::PointNav, PointNavAnswer, "pointnav_msgpack");

/// An oracle behind a layer; implements the oracle's own trait.
pub struct Layered<'a, L, O: ?Sized + 'a> {
    layer: &'a L,
    inner: &'a mut O,
}

impl<'a, L: Layer> Vlm for Layered<'a, L, dyn Vlm + 'a> {
    fn model(&self) -> &str {
        self.inner.model()
    }
    fn is_simulated(&self) -> bool {
        self.inner.is_simulated()
    }
    fn query(&mut self, req: &VlmRequest) -> Result<VlmReply, VlmError> {
        let r = Request::new(vlm_fields(req), self.inner.is_simulated());
        let inner = &mut *self.inner;
        self.layer.around::<VlmCalls>(&r, || inner.query(req))
    }
}

impl<'a, L: Layer> Detector for Layered<'a, L, dyn Detector + 'a> {
    fn id(&self) -> &str {
        self.inner.id()
    }
    fn is_simulated(&self) -> bool {
        self.inner.is_simulated()
    }
    fn detect(&mut self, frame: &Arc<Frame>) -> Result<Vec<Detection>, OracleError> {
        let r = Request::new(detector_fields(self.inner.id(), frame), self.inner.is_simulated());
        let inner = &mut *self.inner;
        self.layer.around::<DetectorCalls>(&r, || inner.detect(frame))
    }
}

impl<'a, L: Layer> Segmenter for Layered<'a, L, dyn Segmenter + 'a> {
    fn id(&self) -> &str {
        self.inner.id()
    }
    fn is_simulated(&self) -> bool {
        self.inner.is_simulated()
    }
    fn segment(&mut self, frame: &Arc<Frame>, bbox: [f32; 4]) -> Result<Mask, OracleError> {
        let r = Request::new(segmenter_fields(self.inner.id(), frame, bbox), self.inner.is_simulated());
        let inner = &mut *self.inner;
        self.layer.around::<SegmenterCalls>(&r, || inner.segment(frame, bbox))
    }
}

impl<'a, L: Layer> PointNavPolicy for Layered<'a, L, dyn PointNavPolicy + 'a> {
    fn id(&self) -> &str {
        self.inner.id()
    }
    fn is_simulated(&self) -> bool {
        self.inner.is_simulated()
    }
    fn act(&mut self, req: &PointNavRequest<'_>) -> Result<PointNavAnswer, OracleError> {
        let r = Request::new(pointnav_fields(self.inner.id(), req), self.inner.is_simulated());
        let inner = &mut *self.inner;
        self.layer.around::<PointNavCalls>(&r, || inner.act(req))
    }
}

/// A whole oracle bundle behind one layer; [`LayeredOracles::oracles`] lends it on.
pub struct LayeredOracles<'a, L> {
    vlm: Option<Layered<'a, L, dyn Vlm + 'a>>,
    detector: Layered<'a, L, dyn Detector + 'a>,
    segmenter: Layered<'a, L, dyn Segmenter + 'a>,
    pointnav: Option<Layered<'a, L, dyn PointNavPolicy + 'a>>,
}

impl<'a, L: Layer> LayeredOracles<'a, L> {
    pub fn new<'o: 'a>(layer: &'a L, o: Oracles<'o>) -> Self {
        // Each trait object is coerced to the layer's lifetime, one at a time (`&mut`
        // is invariant, so the bundle as a whole cannot be).
        let vlm = o.vlm.map(|v| -> &'a mut (dyn Vlm + 'a) { v });
        let detector: &'a mut (dyn Detector + 'a) = o.detector;
        let segmenter: &'a mut (dyn Segmenter + 'a) = o.segmenter;
        let pointnav = o.pointnav.map(|p| -> &'a mut (dyn PointNavPolicy + 'a) { p });
        LayeredOracles {
            vlm: vlm.map(|inner| Layered { layer, inner }),
            detector: Layered { layer, inner: detector },
            segmenter: Layered { layer, inner: segmenter },
            pointnav: pointnav.map(|inner| Layered { layer, inner }),
        }
    }

    pub fn oracles(&mut self) -> Oracles<'_> {
        Oracles {
            vlm: self.vlm.as_mut().map(|v| v as &mut dyn Vlm),
            detector: &mut self.detector,
            segmenter: &mut self.segmenter,
            pointnav: self.pointnav.as_mut().map(|p| p as &mut dyn PointNavPolicy),
        }
    }
}
