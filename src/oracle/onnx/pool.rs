//! Loaded models kept between episodes: an episode takes an idle instance of its model
//! (by file and options) or loads one, and gives it back when it ends. So a run loads each
//! model at most once per worker thread, not once per episode. The models are stateless
//! between requests, so which instance answers changes nothing.

use super::{options, OnnxDetector, OnnxPointNav, OnnxSegmenter};
use crate::oracle::detector::{Detection, Detector};
use crate::oracle::frame::Frame;
use crate::oracle::pointnav::{PointNavAnswer, PointNavPolicy, PointNavRequest};
use crate::oracle::segmenter::{Mask, Segmenter};
use crate::oracle::OracleError;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::{Arc, Mutex};

/// Idle instances by model key.
type Idle<T> = Mutex<BTreeMap<String, Vec<T>>>;

static DETECTORS: Idle<OnnxDetector> = Mutex::new(BTreeMap::new());
static SEGMENTERS: Idle<OnnxSegmenter> = Mutex::new(BTreeMap::new());
static POINTNAVS: Idle<OnnxPointNav> = Mutex::new(BTreeMap::new());

/// A loaded model borrowed from its pool for one episode.
pub struct Pooled<T: 'static> {
    item: Option<T>,
    key: String,
    pool: &'static Idle<T>,
}

impl<T> Drop for Pooled<T> {
    fn drop(&mut self) {
        if let Some(item) = self.item.take() {
            self.pool.lock().unwrap_or_else(|e| e.into_inner()).entry(std::mem::take(&mut self.key)).or_default().push(item);
        }
    }
}

impl<T> Pooled<T> {
    fn get(&mut self) -> &mut T {
        self.item.as_mut().expect("present until dropped")
    }
    fn peek(&self) -> &T {
        self.item.as_ref().expect("present until dropped")
    }
}

fn take<T>(pool: &'static Idle<T>, files: &[&Path], load: impl FnOnce() -> Result<T, OracleError>) -> Result<Pooled<T>, OracleError> {
    let key = format!("{files:?} {:?}", options());
    let idle = pool.lock().unwrap_or_else(|e| e.into_inner()).get_mut(&key).and_then(Vec::pop);
    let item = match idle {
        Some(i) => i,
        None => load()?,
    };
    Ok(Pooled { item: Some(item), key, pool })
}

/// The YOLO detector at `path`, loaded or idle.
pub fn detector(path: &Path) -> Result<Pooled<OnnxDetector>, OracleError> {
    take(&DETECTORS, &[path], || OnnxDetector::load(path))
}

/// The Mobile-SAM encoder and decoder, loaded or idle.
pub fn segmenter(encoder: &Path, decoder: &Path) -> Result<Pooled<OnnxSegmenter>, OracleError> {
    take(&SEGMENTERS, &[encoder, decoder], || OnnxSegmenter::load(encoder, decoder))
}

/// The PointNav policy at `path`, loaded or idle.
pub fn pointnav(path: &Path) -> Result<Pooled<OnnxPointNav>, OracleError> {
    take(&POINTNAVS, &[path], || OnnxPointNav::load(path))
}

impl Detector for Pooled<OnnxDetector> {
    fn id(&self) -> &str {
        self.peek().id()
    }
    fn detect(&mut self, frame: &Arc<Frame>) -> Result<Vec<Detection>, OracleError> {
        self.get().detect(frame)
    }
    fn is_simulated(&self) -> bool {
        self.peek().is_simulated()
    }
}

impl Segmenter for Pooled<OnnxSegmenter> {
    fn id(&self) -> &str {
        self.peek().id()
    }
    fn segment(&mut self, frame: &Arc<Frame>, bbox: [f32; 4]) -> Result<Mask, OracleError> {
        self.get().segment(frame, bbox)
    }
    fn is_simulated(&self) -> bool {
        self.peek().is_simulated()
    }
}

impl PointNavPolicy for Pooled<OnnxPointNav> {
    fn id(&self) -> &str {
        self.peek().id()
    }
    fn act(&mut self, req: &PointNavRequest<'_>) -> Result<PointNavAnswer, OracleError> {
        self.get().act(req)
    }
    fn is_simulated(&self) -> bool {
        self.peek().is_simulated()
    }
}
