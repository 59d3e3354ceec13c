//! The recorded environment: observation i is the trace's observation of step i, and the
//! action the agent asks for at step i must be the one recorded. Frames stream from the
//! file, read ahead on a second thread (decompressed, decoded, hashed, their depth-band
//! pass done) so reading overlaps the agent's work.

use crate::math::Pose2;
use crate::oracle::env::{CameraSpec, Env, EnvError, EpisodeMeasures, Observation};
use crate::oracle::frame::Frame;
use crate::oracle::key::KEY_SCHEMA;
use crate::oracle::{Divergence, DivergenceKind, EpisodeDivergence};
use crate::run::{Meta, Trace};
use crate::task::Action;
use crate::trace::reader::FrameCursor;
use crate::trace::schema::ObservationMsg;
use crate::trace::TraceError;
use serde_json::Value;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Arc;

/// The recorded environment: observation i is the trace's observation of step i, its frames
/// streamed from the file by a [`FrameCursor`]. Replayed frames carry no semantics (only
/// simulated oracles read them, and a replay answers every oracle from the trace).
pub struct ReplayEnv<'t> {
    trace: &'t Trace,
    step: &'t AtomicU32,
    cam: CameraSpec,
    frames: FrameCursor<'t, Meta>,
    /// The last observation served (a stop repeats it).
    last: Option<Observation>,
    ahead: Option<std::sync::mpsc::Receiver<Prefetched>>,
}

impl<'t> ReplayEnv<'t> {
    pub fn new(trace: &'t Trace, step: &'t AtomicU32) -> Result<Self, TraceError> {
        Ok(ReplayEnv { trace, step, cam: trace.header.config.camera, frames: FrameCursor::new(trace, false)?, last: None, ahead: None })
    }

    /// Frames read ahead by another thread, in step order; observations are then taken
    /// from it (the env's own cursor serves anything asked out of order).
    pub(super) fn prefetched(mut self, rx: std::sync::mpsc::Receiver<Prefetched>) -> Self {
        self.ahead = Some(rx);
        self
    }

    /// The prefetched frame of `step`, when the read-ahead has it; None (and no more
    /// read-ahead) when it has gone past it or stopped.
    fn take_prefetched(&mut self, step: u32) -> Option<Result<Arc<Frame>, RecordedFrameError>> {
        let rx = self.ahead.as_ref()?;
        while let Ok((s, frame)) = rx.recv() {
            if s == step {
                return Some(frame);
            }
            if s > step {
                break;
            }
        }
        self.ahead = None;
        None
    }

    fn observation(&mut self, step: u32) -> Result<Observation, EnvError> {
        if let Some(o) = self.last.as_ref().filter(|o| o.step == step) {
            return Ok(o.clone());
        }
        let t = self.trace;
        let o = t.observations.iter().find(|o| o.step == step).ok_or_else(|| {
            EnvError::Divergence(Box::new(Divergence {
                episode: t.header.episode.id.clone(),
                step,
                kind: DivergenceKind::Episode(EpisodeDivergence::Length),
                recorded: Value::from(format!("the trace ends after step {}", t.observations.len().saturating_sub(1))),
                now: Value::from(format!("the agent asks for step {step}")),
                differing_fields: Vec::new(),
            }))
        })?;
        let frame = match self.take_prefetched(step) {
            Some(f) => f,
            None => load_frame(t, &mut self.frames, o).map(Arc::new),
        }
        .map_err(|e| EnvError::Failed(e.to_string()))?;
        let obs = Observation { step, frame, odometry: o.odometry };
        self.last = Some(obs.clone());
        Ok(obs)
    }
}

impl Env for ReplayEnv<'_> {
    fn camera(&self) -> CameraSpec {
        self.cam
    }
    fn reset(&mut self) -> Result<Observation, EnvError> {
        self.step.store(0, Ordering::Relaxed);
        self.observation(0)
    }
    fn step(&mut self, action: Action) -> Result<Observation, EnvError> {
        let step = self.step.load(Ordering::Relaxed);
        let recorded = self.trace.actions.iter().find(|a| a.step == step).map(|a| a.action);
        if recorded != Some(action) {
            return Err(EnvError::Divergence(Box::new(Divergence {
                episode: self.trace.header.episode.id.clone(),
                step,
                kind: DivergenceKind::Episode(EpisodeDivergence::Action),
                recorded: serde_json::to_value(recorded).unwrap_or(Value::Null),
                now: serde_json::to_value(action).unwrap_or(Value::Null),
                differing_fields: Vec::new(),
            })));
        }
        self.step.store(step + 1, Ordering::Relaxed);
        if action == Action::Stop {
            return self.observation(step);
        }
        self.observation(step + 1)
    }
    fn done(&self) -> bool {
        // The recording ended here without a stop or the step limit: the env ended it.
        let step = self.step.load(Ordering::Relaxed);
        self.trace.footer.is_some() && step > 0 && !self.trace.actions.iter().any(|a| a.step >= step)
    }
    fn measures(&self) -> EpisodeMeasures {
        self.trace
            .footer
            .as_ref()
            .and_then(|f| f.measures)
            .unwrap_or_else(|| EpisodeMeasures::unfinished(self.step.load(Ordering::Relaxed)))
    }
    fn true_pose(&self) -> Pose2 {
        Pose2::default()
    }
    /// The recorded result's: they crossed the boundary when the trace was recorded.
    fn env_metrics(&self) -> std::collections::BTreeMap<String, f64> {
        self.trace.footer.as_ref().and_then(|f| f.result.as_ref()).map(|r| r.env_metrics.clone()).unwrap_or_default()
    }
}

/// How many frames the prefetching thread may run ahead.
pub(super) const PREFETCH_FRAMES: usize = 2;

/// A frame read ahead for observation `step`, or why it could not be read.
type Prefetched = (u32, Result<Arc<Frame>, RecordedFrameError>);

/// Reads every observation's frames in step order and sends them, until the receiver goes
/// (each with its image hash, recorded or computed here, and its obstacle band pass done
/// here for the recorded camera and agent configuration).
pub(super) fn prefetch_frames(trace: &Trace, tx: std::sync::mpsc::SyncSender<Prefetched>) {
    let Ok(mut cursor) = FrameCursor::new(trace, false) else { return };
    let cfg = &trace.header.config;
    for o in &trace.observations {
        let band = crate::core::obstacle_map::band_spec(o.width, o.height, &cfg.camera, &cfg.agent.obstacle);
        let frame = load_frame(trace, &mut cursor, o).map(|f| {
            f.rgb_sha256();
            crate::core::depth_band::prepare(&f, band);
            Arc::new(f)
        });
        if tx.send((o.step, frame)).is_err() {
            return;
        }
    }
}

/// Why a recorded frame cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum RecordedFrameError {
    #[error(transparent)]
    Read(#[from] crate::trace::TraceError),
    #[error("{path}: observation {step} has the wrong size")]
    WrongSize { path: String, step: u32 },
}

/// The frame of a recorded observation (RGB and depth; no semantics), size-checked.
fn load_frame(t: &Trace, frames: &mut FrameCursor<'_, Meta>, o: &ObservationMsg) -> Result<Frame, RecordedFrameError> {
    let rgb = frames.fetch(&o.rgb)?;
    let depth = frames.fetch_with(&o.depth, f32_le)?;
    let n = o.width as usize * o.height as usize;
    if rgb.len() != n * 3 || depth.as_ref().is_none_or(|d| d.len() != n) {
        return Err(RecordedFrameError::WrongSize { path: t.path.clone(), step: o.step });
    }
    let frame = Frame::new(o.width, o.height, rgb, depth.unwrap_or_default(), None);
    // The recorded image hash serves when it was made the way keys are made now.
    let recorded = o.image_sha256.as_deref().filter(|_| t.header.key_schema == KEY_SCHEMA).and_then(|h| hex::decode(h).ok());
    Ok(match recorded.and_then(|h| <[u8; 32]>::try_from(h).ok()) {
        Some(sha) => frame.with_rgb_sha256(sha),
        None => frame,
    })
}

/// Little-endian f32s from bytes (None unless a whole number of them): one copy.
fn f32_le(bytes: &[u8]) -> Option<Vec<f32>> {
    if !bytes.len().is_multiple_of(4) {
        return None;
    }
    let n = bytes.len() / 4;
    let mut v: Vec<f32> = Vec::with_capacity(n);
    // SAFETY: the capacity holds n f32s = bytes.len() bytes; every bit pattern is a valid
    // f32, so the copied elements are initialised. (Zero-filling first cost 6 % of a
    // 640×480 replay's read-ahead thread.)
    unsafe {
        std::ptr::copy_nonoverlapping(bytes.as_ptr(), v.as_mut_ptr().cast::<u8>(), bytes.len());
        v.set_len(n);
    }
    if cfg!(target_endian = "big") {
        v.iter_mut().for_each(|x| *x = f32::from_bits(x.to_bits().swap_bytes()));
    }
    Some(v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::read_trace;
    use std::path::Path;

    fn shipped() -> Trace {
        read_trace(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/traces/builtin-2024-0019.full.mcap"))).unwrap()
    }

    #[test]
    fn read_ahead_frames_are_used_in_order_and_passed_over_out_of_order() {
        let t = shipped();
        let step = AtomicU32::new(0);
        let (w, h) = (t.observations[0].width as usize, t.observations[0].height as usize);
        let marked = || Arc::new(Frame::new(w as u32, h as u32, vec![7; w * h * 3], vec![1.0; w * h], None));
        // In order: the read-ahead's frame is the observation's.
        let (tx, rx) = std::sync::mpsc::sync_channel(4);
        tx.send((0, Ok(marked()))).unwrap();
        let mut env = ReplayEnv::new(&t, &step).unwrap().prefetched(rx);
        assert!(env.observation(0).unwrap().frame.rgb.iter().all(|&v| v == 7));
        // The read-ahead is past the step asked for: the env reads it itself, and stops
        // using the read-ahead.
        let (tx, rx) = std::sync::mpsc::sync_channel(4);
        tx.send((3, Ok(marked()))).unwrap();
        let mut env = ReplayEnv::new(&t, &step).unwrap().prefetched(rx);
        let mut direct = ReplayEnv::new(&t, &step).unwrap();
        let (a, b) = (env.observation(1).unwrap(), direct.observation(1).unwrap());
        assert_eq!(a.frame.rgb, b.frame.rgb);
        assert_eq!(a.frame.depth, b.frame.depth);
        assert!(env.ahead.is_none());
        // A read-ahead that fails passes its error on.
        let (tx, rx) = std::sync::mpsc::sync_channel(4);
        tx.send((0, Err(RecordedFrameError::WrongSize { path: "x.mcap".into(), step: 0 }))).unwrap();
        let mut env = ReplayEnv::new(&t, &step).unwrap().prefetched(rx);
        assert!(matches!(env.observation(0), Err(EnvError::Failed(m)) if m.contains("x.mcap: observation 0 has the wrong size")));
    }

    #[test]
    fn prefetched_frames_equal_direct_ones() {
        let t = shipped();
        let step = AtomicU32::new(0);
        let (tx, rx) = std::sync::mpsc::sync_channel(PREFETCH_FRAMES);
        std::thread::scope(|s| {
            s.spawn(|| prefetch_frames(&t, tx));
            let mut ahead = ReplayEnv::new(&t, &step).unwrap().prefetched(rx);
            let mut direct = ReplayEnv::new(&t, &step).unwrap();
            for o in &t.observations {
                let (a, b) = (ahead.observation(o.step).unwrap(), direct.observation(o.step).unwrap());
                assert_eq!(a.frame.rgb_sha256(), b.frame.rgb_sha256());
                assert_eq!(a.frame.depth, b.frame.depth);
            }
            assert!(ahead.ahead.is_some(), "in step order the read-ahead serves every frame");
        });
    }
}
