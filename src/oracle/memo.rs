//! One answer per request: the episode's memo at the oracle boundary.
//!
//! A request key ([`crate::trace::key`]) holds everything that determines an answer, so a
//! request whose key was answered earlier in the episode is served that answer again
//! without a call: a live VLM (or detector, segmenter, PointNav policy) is never asked the
//! same question twice — the initial turn ends where it began, a blocked agent sees the
//! same view. Only answers are kept: a failed call is made again when asked again.
//!
//! Promises: the same sequence of requests gets the same sequence of answers whether the
//! oracle is live, simulated or replayed (a replay's oracles are wrapped too), so a
//! recording and its replay agree even when a live server would not repeat itself; at
//! most one live call per distinct key and episode.

use crate::oracle::detector::{Detection, Detector};
use crate::oracle::env::Frame;
use crate::oracle::pointnav::{PointNavAnswer, PointNavPolicy, PointNavRequest};
use crate::oracle::segmenter::{Mask, Segmenter};
use crate::oracle::vlm::{Vlm, VlmError, VlmReply, VlmRequest};
use crate::oracle::{OracleError, Oracles};
use crate::trace::key::{detector_fields, key_of, pointnav_fields, segmenter_fields, vlm_fields};
use std::collections::BTreeMap;
use std::sync::Arc;

/// The answers of one oracle so far, by request key.
struct Seen<T> {
    answers: BTreeMap<String, T>,
    hits: u32,
}

impl<T: Clone> Seen<T> {
    fn new() -> Self {
        Seen { answers: BTreeMap::new(), hits: 0 }
    }

    fn answer<E>(&mut self, key: String, call: impl FnOnce() -> Result<T, E>) -> Result<T, E> {
        if let Some(a) = self.answers.get(&key) {
            self.hits += 1;
            return Ok(a.clone());
        }
        let a = call()?;
        self.answers.insert(key, a.clone());
        Ok(a)
    }
}

/// The memo of one episode, for all of its oracles.
pub struct Memo {
    vlm: Seen<VlmReply>,
    detector: Seen<Vec<Detection>>,
    segmenter: Seen<Mask>,
    pointnav: Seen<PointNavAnswer>,
}

impl Default for Memo {
    fn default() -> Self {
        Memo { vlm: Seen::new(), detector: Seen::new(), segmenter: Seen::new(), pointnav: Seen::new() }
    }
}

impl Memo {
    /// The oracles, each behind this memo.
    pub fn wrap<'m, 'o: 'm>(&'m mut self, o: Oracles<'o>) -> MemoOracles<'m> {
        // (Each trait object is coerced to the memo's lifetime, one at a time.)
        let vlm = o.vlm.map(|v| -> &'m mut dyn Vlm { v });
        let pointnav = o.pointnav.map(|p| -> &'m mut dyn PointNavPolicy { p });
        MemoOracles {
            vlm: vlm.map(|inner| MemoVlm { inner, seen: &mut self.vlm }),
            detector: MemoDetector { inner: o.detector, seen: &mut self.detector },
            segmenter: MemoSegmenter { inner: o.segmenter, seen: &mut self.segmenter },
            pointnav: pointnav.map(|inner| MemoPointNav { inner, seen: &mut self.pointnav }),
        }
    }

    /// How many requests were served from the memo (by oracle: VLM, detector, segmenter,
    /// PointNav policy).
    pub fn hits(&self) -> [u32; 4] {
        [self.vlm.hits, self.detector.hits, self.segmenter.hits, self.pointnav.hits]
    }
}

/// The wrapped oracles; [`MemoOracles::oracles`] lends them to an agent step.
pub struct MemoOracles<'m> {
    vlm: Option<MemoVlm<'m>>,
    detector: MemoDetector<'m>,
    segmenter: MemoSegmenter<'m>,
    pointnav: Option<MemoPointNav<'m>>,
}

impl MemoOracles<'_> {
    pub fn oracles(&mut self) -> Oracles<'_> {
        Oracles {
            vlm: self.vlm.as_mut().map(|v| v as &mut dyn Vlm),
            detector: &mut self.detector,
            segmenter: &mut self.segmenter,
            pointnav: self.pointnav.as_mut().map(|p| p as &mut dyn PointNavPolicy),
        }
    }
}

struct MemoVlm<'m> {
    inner: &'m mut dyn Vlm,
    seen: &'m mut Seen<VlmReply>,
}

impl Vlm for MemoVlm<'_> {
    fn model(&self) -> &str {
        self.inner.model()
    }
    fn is_simulated(&self) -> bool {
        self.inner.is_simulated()
    }
    fn query(&mut self, req: &VlmRequest) -> Result<VlmReply, VlmError> {
        let inner = &mut *self.inner;
        self.seen.answer(key_of(&vlm_fields(req)), || inner.query(req))
    }
}

struct MemoDetector<'m> {
    inner: &'m mut dyn Detector,
    seen: &'m mut Seen<Vec<Detection>>,
}

impl Detector for MemoDetector<'_> {
    fn id(&self) -> &str {
        self.inner.id()
    }
    fn is_simulated(&self) -> bool {
        self.inner.is_simulated()
    }
    fn detect(&mut self, frame: &Arc<Frame>) -> Result<Vec<Detection>, OracleError> {
        let key = key_of(&detector_fields(self.inner.id(), frame));
        let inner = &mut *self.inner;
        self.seen.answer(key, || inner.detect(frame))
    }
}

struct MemoSegmenter<'m> {
    inner: &'m mut dyn Segmenter,
    seen: &'m mut Seen<Mask>,
}

impl Segmenter for MemoSegmenter<'_> {
    fn id(&self) -> &str {
        self.inner.id()
    }
    fn is_simulated(&self) -> bool {
        self.inner.is_simulated()
    }
    fn segment(&mut self, frame: &Arc<Frame>, bbox: [f32; 4]) -> Result<Mask, OracleError> {
        let key = key_of(&segmenter_fields(self.inner.id(), frame, bbox));
        let inner = &mut *self.inner;
        self.seen.answer(key, || inner.segment(frame, bbox))
    }
}

struct MemoPointNav<'m> {
    inner: &'m mut dyn PointNavPolicy,
    seen: &'m mut Seen<PointNavAnswer>,
}

impl PointNavPolicy for MemoPointNav<'_> {
    fn id(&self) -> &str {
        self.inner.id()
    }
    fn is_simulated(&self) -> bool {
        self.inner.is_simulated()
    }
    fn act(&mut self, req: &PointNavRequest<'_>) -> Result<PointNavAnswer, OracleError> {
        let key = key_of(&pointnav_fields(self.inner.id(), req));
        let inner = &mut *self.inner;
        self.seen.answer(key, || inner.act(req))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::oracle::vlm::{SamplingParams, VlmTask};
    use crate::task::Category;

    /// A live VLM that never repeats itself and fails its first call.
    struct Fickle {
        calls: u32,
    }

    impl Vlm for Fickle {
        fn model(&self) -> &str {
            "fickle"
        }
        fn query(&mut self, _: &VlmRequest) -> Result<VlmReply, VlmError> {
            self.calls += 1;
            if self.calls == 1 {
                return Err(VlmError::Failed { endpoint: "test".into(), message: "timed out".into() });
            }
            Ok(VlmReply { text: format!("answer {}", self.calls) })
        }
    }

    struct NoDetector;
    impl Detector for NoDetector {
        fn id(&self) -> &str {
            "none"
        }
        fn detect(&mut self, _: &Arc<Frame>) -> Result<Vec<Detection>, OracleError> {
            Ok(Vec::new())
        }
    }
    struct NoSegmenter;
    impl Segmenter for NoSegmenter {
        fn id(&self) -> &str {
            "none"
        }
        fn segment(&mut self, _: &Arc<Frame>, _: [f32; 4]) -> Result<Mask, OracleError> {
            Err(OracleError::Unavailable("none".into()))
        }
    }

    fn request(prompt: &str) -> VlmRequest {
        VlmRequest {
            model: "fickle".into(),
            task: VlmTask::Verify { target: Category::Chair, bbox: [0.0, 0.0, 1.0, 1.0] },
            prompt: prompt.into(),
            template_sha256: "t".into(),
            image: Arc::new(Frame::blank(4, 3)),
            params: SamplingParams::default(),
        }
    }

    #[test]
    fn a_request_is_answered_once_and_a_failure_is_asked_again() {
        let (mut vlm, mut det, mut seg) = (Fickle { calls: 0 }, NoDetector, NoSegmenter);
        let mut memo = Memo::default();
        {
            let mut m = memo.wrap(Oracles { vlm: Some(&mut vlm), detector: &mut det, segmenter: &mut seg, pointnav: None });
            let mut o = m.oracles();
            let v = o.vlm.as_mut().unwrap();
            assert!(v.query(&request("a")).is_err(), "the failure is passed on");
            assert_eq!(v.query(&request("a")).unwrap().text, "answer 2", "and asked again");
            assert_eq!(v.query(&request("a")).unwrap().text, "answer 2", "then answered from the memo");
            assert_eq!(v.query(&request("b")).unwrap().text, "answer 3", "another request is a call");
            let frame = Arc::new(Frame::blank(4, 3));
            o.detector.detect(&frame).unwrap();
            o.detector.detect(&frame).unwrap();
        }
        assert_eq!(vlm.calls, 3);
        assert_eq!(memo.hits(), [1, 1, 0, 0]);
    }
}
