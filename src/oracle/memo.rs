//! One answer per request: the episode's memo at the oracle boundary.
//!
//! A request key ([`crate::oracle::key`]) holds everything that determines an answer, so a
//! request whose key was answered earlier in the episode is served that answer again
//! without a call: a live VLM (or detector, segmenter, PointNav policy) is never asked the
//! same question twice — the initial turn ends where it began, a blocked agent sees the
//! same view. Only answers are kept: a failed call is made again when asked again.
//!
//! Promises: the same sequence of requests gets the same sequence of answers whether the
//! oracle is live, simulated or replayed (a replay's oracles are wrapped too), so a
//! recording and its replay agree even when a live server would not repeat itself; at
//! most one live call per distinct key and episode.

use crate::oracle::layer::{Exchange, Layer, Request};
use crate::oracle::OracleKind;
use std::any::Any;
use std::collections::BTreeMap;
use std::sync::Mutex;

/// The memo of one episode, for all of its oracles: a [`Layer`] that answers a key it has
/// answered before without calling through.
#[derive(Default)]
pub struct Memo {
    /// Answers by oracle and request key (each oracle's answer type, boxed).
    answers: Mutex<BTreeMap<(OracleKind, String), Box<dyn Any + Send>>>,
    hits: Mutex<[u32; 4]>,
}

impl Memo {
    /// How many requests were served from the memo, by oracle ([`OracleKind::ALL`] order:
    /// VLM, detector, segmenter, PointNav policy).
    pub fn hits(&self) -> [u32; 4] {
        *self.hits.lock().unwrap_or_else(|p| p.into_inner())
    }
}

impl Layer for Memo {
    fn around<X: Exchange>(&self, req: &Request, call: impl FnOnce() -> Result<X::Answer, X::Error>) -> Result<X::Answer, X::Error> {
        let slot = (X::KIND, req.key.clone());
        let known = self.answers.lock().unwrap_or_else(|p| p.into_inner()).get(&slot).and_then(|a| a.downcast_ref::<X::Answer>()).cloned();
        if let Some(a) = known {
            self.hits.lock().unwrap_or_else(|p| p.into_inner())[X::KIND.index()] += 1;
            return Ok(a);
        }
        // No lock is held across the call: the layers inside take their own.
        let a = call()?;
        self.answers.lock().unwrap_or_else(|p| p.into_inner()).insert(slot, Box::new(a.clone()));
        Ok(a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::oracle::detector::{Detection, Detector};
    use crate::oracle::frame::Frame;
    use crate::oracle::layer::LayeredOracles;
    use crate::oracle::segmenter::{Mask, Segmenter};
    use crate::oracle::vlm::{SamplingParams, Vlm, VlmError, VlmReply, VlmRequest};
    use crate::oracle::{OracleError, Oracles};
    use std::sync::Arc;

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
            prompt: prompt.into(),
            template_sha256: "t".into(),
            images: vec![Arc::new(Frame::blank(4, 3))],
            params: SamplingParams::default(),
        }
    }

    #[test]
    fn a_request_is_answered_once_and_a_failure_is_asked_again() {
        let (mut vlm, mut det, mut seg) = (Fickle { calls: 0 }, NoDetector, NoSegmenter);
        let memo = Memo::default();
        {
            let mut m =
                LayeredOracles::new(&memo, Oracles { vlm: Some(&mut vlm), detector: &mut det, segmenter: &mut seg, pointnav: None });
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
