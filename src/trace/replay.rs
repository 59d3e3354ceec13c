//! Replay: the oracle traits implemented by lookup in a trace, the replay driver that
//! verifies every step's state hash, and the record/fill driver.
//!
//! Request matching: an oracle request is answered when its key (see [`super::key`])
//! equals a recorded request's key — exact match on every determining field, nothing
//! else. The environment is matched by position: the observation of step i, and the
//! action executed at step i must be the one the agent asks for now.

use crate::core::agent::StepRecord;
use crate::eval::episodes::EpisodeSpec;
use crate::eval::runner::{builtin_env, component_seed, drive, Artifacts, EpisodeResult, RunConfig, RunError, SimOracles};
use crate::math::Pose2;
use crate::oracle::detector::{Detection, Detector};
use crate::oracle::env::{CameraSpec, Env, EnvError, EpisodeMeasures, Frame, Observation};
use crate::oracle::pointnav::{PointNavAnswer, PointNavPolicy, PointNavRequest};
use crate::oracle::segmenter::{Mask, Segmenter};
use crate::oracle::vlm::prompt::Prompts;
use crate::oracle::vlm::{Vlm, VlmError, VlmReply, VlmRequest};
use crate::oracle::{OracleError, Oracles};
use crate::task::action::Action;
use crate::trace::key::{detector_fields, diff, key_of, pointnav_fields, segmenter_fields, vlm_fields};
use crate::trace::reader::{FrameCursor, Trace};
use crate::trace::record::{Recorder, RecordingDetector, RecordingEnv, RecordingPointNav, RecordingSegmenter, RecordingVlm};
use crate::trace::schema::{Footer, Header, ObservationMsg, OracleMsg};
use crate::trace::writer::TraceWriter;
use crate::trace::{Divergence, TraceError, FORMAT_VERSION, KEY_SCHEMA};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Arc;

/// The trace's oracle answers, indexed by request key. A key recorded more than once (a
/// failed call asked again: the episode's memo keeps only answers) is served in recorded
/// order, its last exchange from then on.
pub struct Answers<'t> {
    trace: &'t Trace,
    by_key: BTreeMap<&'t str, Vec<&'t OracleMsg>>,
    served: std::sync::Mutex<BTreeMap<&'t str, usize>>,
    step: &'t AtomicU32,
}

impl<'t> Answers<'t> {
    pub fn new(trace: &'t Trace, step: &'t AtomicU32) -> Self {
        let mut by_key: BTreeMap<&str, Vec<&OracleMsg>> = BTreeMap::new();
        for m in &trace.oracles {
            by_key.entry(m.key.as_str()).or_default().push(m);
        }
        Answers { trace, by_key, served: Default::default(), step }
    }

    /// The recorded answer's payload, or the recorded failure.
    fn lookup(&self, fields: &Value) -> Option<Result<&'t [u8], String>> {
        let (&key, exchanges) = self.by_key.get_key_value(key_of(fields).as_str())?;
        let mut served = self.served.lock().unwrap_or_else(|p| p.into_inner());
        let n = served.entry(key).or_insert(0);
        let m = exchanges[(*n).min(exchanges.len() - 1)];
        *n += 1;
        Some(match (&m.response, &m.error) {
            (Some(id), _) => self.trace.blob(id).ok_or_else(|| format!("blob {id} is missing from the trace")),
            (None, e) => Err(e.clone().unwrap_or_else(|| "recorded failure".into())),
        })
    }

    /// A detector or segmenter answer: the recorded payload decoded, the recorded failure,
    /// the live call (fill mode, counted as a miss), or a divergence.
    fn serve<T: serde::de::DeserializeOwned>(
        &self,
        oracle: &str,
        fields: Value,
        misses: &mut u32,
        live: Option<impl FnOnce() -> Result<T, OracleError>>,
    ) -> Result<T, OracleError> {
        match self.lookup(&fields) {
            Some(Ok(bytes)) => rmp_serde::from_slice(bytes)
                .map_err(|e| OracleError::Failed { oracle: format!("{oracle} (replayed)"), message: e.to_string() }),
            Some(Err(e)) => Err(OracleError::Failed { oracle: format!("{oracle} (recorded)"), message: e }),
            None => match live {
                Some(call) => {
                    *misses += 1;
                    call()
                }
                None => Err(OracleError::Divergence(self.miss(oracle, fields))),
            },
        }
    }

    /// The report for a request the trace does not hold: against the closest recorded
    /// request of the same oracle (same step first, then the nearest step).
    fn miss(&self, oracle: &str, fields: Value) -> Box<Divergence> {
        let step = self.step.load(Ordering::Relaxed);
        let closest = self
            .trace
            .oracles
            .iter()
            .filter(|m| m.oracle == oracle)
            .min_by_key(|m| (m.step.abs_diff(step), diff(&m.request, &fields).len(), m.step));
        let (recorded, differing_fields) = match closest {
            Some(m) => (m.request.clone(), diff(&m.request, &fields)),
            None => (Value::Null, Vec::new()),
        };
        Box::new(Divergence {
            episode: self.trace.header.episode.id.clone(),
            step,
            kind: oracle.into(),
            recorded,
            now: fields,
            differing_fields,
        })
    }
}

/// The recorded environment: observation i is the trace's observation of step i, its frames
/// streamed from the file by a [`FrameCursor`]. Replayed frames carry no semantics (only
/// simulated oracles read them, and a replay answers every oracle from the trace).
pub struct ReplayEnv<'t> {
    trace: &'t Trace,
    step: &'t AtomicU32,
    cam: CameraSpec,
    frames: FrameCursor<'t>,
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
    fn prefetched(mut self, rx: std::sync::mpsc::Receiver<Prefetched>) -> Self {
        self.ahead = Some(rx);
        self
    }

    /// The prefetched frame of `step`, when the read-ahead has it; None (and no more
    /// read-ahead) when it has gone past it or stopped.
    fn take_prefetched(&mut self, step: u32) -> Option<Result<Arc<Frame>, String>> {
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
                kind: "length".into(),
                recorded: Value::from(format!("the trace ends after step {}", t.observations.len().saturating_sub(1))),
                now: Value::from(format!("the agent asks for step {step}")),
                differing_fields: Vec::new(),
            }))
        })?;
        let frame = match self.take_prefetched(step) {
            Some(f) => f,
            None => load_frame(t, &mut self.frames, o).map(Arc::new),
        }
        .map_err(EnvError::Failed)?;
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
                kind: "action".into(),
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
    fn measures(&self) -> EpisodeMeasures {
        self.trace.footer.as_ref().and_then(|f| f.measures).unwrap_or(EpisodeMeasures {
            success: false,
            called_stop: false,
            steps: self.step.load(Ordering::Relaxed),
            path_length: 0.0,
            geodesic_start: 0.0,
            distance_to_goal: f64::NAN,
            euclidean_to_goal: f64::NAN,
        })
    }
    fn true_pose(&self) -> Pose2 {
        Pose2::default()
    }
}

/// Replayed VLM; with `live`, misses go to the live VLM (fill mode).
pub struct ReplayVlm<'t, 'l> {
    pub answers: &'t Answers<'t>,
    pub live: Option<&'l mut dyn Vlm>,
    pub model: String,
    pub misses: u32,
}

impl Vlm for ReplayVlm<'_, '_> {
    fn model(&self) -> &str {
        &self.model
    }
    fn is_simulated(&self) -> bool {
        self.live.as_ref().is_none_or(|l| l.is_simulated())
    }
    fn query(&mut self, req: &VlmRequest) -> Result<VlmReply, VlmError> {
        let fields = vlm_fields(req);
        match self.answers.lookup(&fields) {
            Some(Ok(bytes)) => Ok(VlmReply { text: String::from_utf8_lossy(bytes).into_owned() }),
            Some(Err(e)) => Err(VlmError::Recorded(e)),
            None => match self.live.as_deref_mut() {
                Some(live) => {
                    self.misses += 1;
                    live.query(req)
                }
                None => Err(VlmError::Divergence(self.answers.miss("vlm", fields))),
            },
        }
    }
}

pub struct ReplayDetector<'t, 'l> {
    pub answers: &'t Answers<'t>,
    pub live: Option<&'l mut dyn Detector>,
    pub id: String,
    pub misses: u32,
}

impl Detector for ReplayDetector<'_, '_> {
    fn id(&self) -> &str {
        &self.id
    }
    fn is_simulated(&self) -> bool {
        self.live.as_ref().is_none_or(|l| l.is_simulated())
    }
    fn detect(&mut self, frame: &Arc<Frame>) -> Result<Vec<Detection>, OracleError> {
        let fields = detector_fields(&self.id, frame);
        let live = self.live.as_deref_mut().map(|l| move || l.detect(frame));
        self.answers.serve("detector", fields, &mut self.misses, live)
    }
}

pub struct ReplaySegmenter<'t, 'l> {
    pub answers: &'t Answers<'t>,
    pub live: Option<&'l mut dyn Segmenter>,
    pub id: String,
    pub misses: u32,
}

impl Segmenter for ReplaySegmenter<'_, '_> {
    fn id(&self) -> &str {
        &self.id
    }
    fn is_simulated(&self) -> bool {
        self.live.as_ref().is_none_or(|l| l.is_simulated())
    }
    fn segment(&mut self, frame: &Arc<Frame>, bbox: [f32; 4]) -> Result<Mask, OracleError> {
        let fields = segmenter_fields(&self.id, frame, bbox);
        let live = self.live.as_deref_mut().map(|l| move || l.segment(frame, bbox));
        self.answers.serve("segmenter", fields, &mut self.misses, live)
    }
}

pub struct ReplayPointNav<'t, 'l> {
    pub answers: &'t Answers<'t>,
    pub live: Option<&'l mut dyn PointNavPolicy>,
    pub id: String,
    pub misses: u32,
}

impl PointNavPolicy for ReplayPointNav<'_, '_> {
    fn id(&self) -> &str {
        &self.id
    }
    fn is_simulated(&self) -> bool {
        self.live.as_ref().is_none_or(|l| l.is_simulated())
    }
    fn act(&mut self, req: &PointNavRequest<'_>) -> Result<PointNavAnswer, OracleError> {
        let fields = pointnav_fields(&self.id, req);
        let live = self.live.as_deref_mut().map(|l| move || l.act(req));
        self.answers.serve("pointnav", fields, &mut self.misses, live)
    }
}

/// What replaying one trace showed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplayOutcome {
    pub path: String,
    pub id: String,
    pub policy: crate::core::agent::Policy,
    pub steps: u32,
    pub final_hash: String,
    pub recorded_hash: String,
    pub reproduced: bool,
    pub result: Option<EpisodeResult>,
    pub divergence: Option<Divergence>,
    /// The configuration the trace was recorded with (its header's).
    pub config: RunConfig,
}

/// The model ids the trace's oracles answered as (from its requests).
fn recorded_model(trace: &Trace, oracle: &str, fallback: &str) -> String {
    trace
        .oracles
        .iter()
        .find(|m| m.oracle == oracle)
        .and_then(|m| m.request.get("model"))
        .and_then(|v| v.as_str())
        .unwrap_or(fallback)
        .to_string()
}

fn step_divergence(id: &str, now: &StepRecord, recorded: Option<&StepRecord>) -> Box<Divergence> {
    let now_v = serde_json::to_value(now).unwrap_or(Value::Null);
    let rec_v = recorded.map(|r| serde_json::to_value(r).unwrap_or(Value::Null)).unwrap_or(Value::Null);
    let mut fields = diff(&rec_v, &now_v);
    // The hash differs whenever anything does; name it only when nothing else differs.
    if fields.len() > 1 {
        fields.retain(|f| f.field != "hash");
    }
    Box::new(Divergence {
        episode: id.into(),
        step: now.step,
        kind: if recorded.is_some() { "state_hash".into() } else { "length".into() },
        recorded: rec_v,
        now: now_v,
        differing_fields: fields,
    })
}

/// Replays a complete trace with the current code (`prompts` overrides the recorded
/// templates). Errors only for an unusable trace; a divergence is an outcome.
pub fn replay_trace(trace: &Trace, prompts: Option<Arc<Prompts>>) -> Result<ReplayOutcome, TraceError> {
    if let Some(why) = trace.incompleteness() {
        return Err(TraceError::Invalid { path: trace.path.clone(), message: format!("partial trace, not replayable as a whole: {why}") });
    }
    let step = AtomicU32::new(0);
    // A second thread reads, decompresses and decodes the frames ahead of the agent (and
    // hashes each RGB frame for the request keys), so reading overlaps the agent's work.
    let (tx, rx) = std::sync::mpsc::sync_channel(PREFETCH_FRAMES);
    std::thread::scope(|s| {
        s.spawn(move || prefetch_frames(trace, tx));
        let env = ReplayEnv::new(trace, &step)?.prefetched(rx);
        replay_with(trace, prompts, &step, env)
    })
}

/// How many frames the prefetching thread may run ahead.
const PREFETCH_FRAMES: usize = 2;

/// A frame read ahead for observation `step`, or why it could not be read.
type Prefetched = (u32, Result<Arc<Frame>, String>);

/// Reads every observation's frames in step order and sends them, until the receiver goes
/// (each with its image hash, recorded or computed here, and its obstacle band pass done
/// here for the recorded camera and agent configuration).
fn prefetch_frames(trace: &Trace, tx: std::sync::mpsc::SyncSender<Prefetched>) {
    let Ok(mut cursor) = FrameCursor::new(trace, false) else { return };
    let cfg = &trace.header.config;
    for o in &trace.observations {
        let band = crate::core::obstacle_map::band_spec(o.width, o.height, &cfg.camera, &cfg.agent.obstacle);
        let frame = load_frame(trace, &mut cursor, o).map(|f| {
            f.rgb_sha256();
            f.prepare_band(band);
            Arc::new(f)
        });
        if tx.send((o.step, frame)).is_err() {
            return;
        }
    }
}

/// The frame of a recorded observation (RGB and depth; no semantics), size-checked.
fn load_frame(t: &Trace, frames: &mut FrameCursor<'_>, o: &ObservationMsg) -> Result<Frame, String> {
    let rgb = frames.fetch(&o.rgb).map_err(|e| e.to_string())?;
    let depth = frames.fetch_with(&o.depth, f32_le).map_err(|e| e.to_string())?;
    let n = o.width as usize * o.height as usize;
    if rgb.len() != n * 3 || depth.as_ref().is_none_or(|d| d.len() != n) {
        return Err(format!("{}: observation {} has the wrong size", t.path, o.step));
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

fn replay_with(
    trace: &Trace,
    prompts: Option<Arc<Prompts>>,
    step: &AtomicU32,
    mut env: ReplayEnv<'_>,
) -> Result<ReplayOutcome, TraceError> {
    let cfg: &RunConfig = &trace.header.config;
    let spec = &trace.header.episode;
    let prompts = prompts.unwrap_or_else(|| Arc::new(trace.header.prompts.clone()));
    let answers = Answers::new(trace, step);
    let mut vlm =
        ReplayVlm { answers: &answers, live: None, model: recorded_model(trace, "vlm", crate::oracle::vlm::sim::SIM_VLM_MODEL), misses: 0 };
    let mut det = ReplayDetector {
        answers: &answers,
        live: None,
        id: recorded_model(trace, "detector", crate::oracle::detector::SIM_DETECTOR_ID),
        misses: 0,
    };
    let mut seg = ReplaySegmenter {
        answers: &answers,
        live: None,
        id: recorded_model(trace, "segmenter", crate::oracle::segmenter::SIM_SEGMENTER_ID),
        misses: 0,
    };
    let mut pn = ReplayPointNav { answers: &answers, live: None, id: recorded_model(trace, "pointnav", "none-recorded"), misses: 0 };
    let recorded_hash = trace.footer.as_ref().map(|f| f.final_hash.clone()).unwrap_or_default();
    let mut i = 0usize;
    let mut last_hash = String::new();
    let oracles = Oracles {
        vlm: if cfg.agent.policy.uses_vlm() { Some(&mut vlm) } else { None },
        detector: &mut det,
        segmenter: &mut seg,
        pointnav: if cfg.agent.learned_pointnav { Some(&mut pn) } else { None },
    };
    let r = drive(cfg, &prompts, spec, &mut env, oracles, |rec, _| {
        let recorded = trace.steps.get(i);
        i += 1;
        last_hash = rec.hash.clone();
        match recorded {
            Some(r) if r.hash == rec.hash => Ok(()),
            other => Err(RunError::Diverged(step_divergence(&spec.id, rec, other))),
        }
    });
    let mk = |steps: u32, final_hash: String, result: Option<EpisodeResult>, divergence: Option<Divergence>| ReplayOutcome {
        path: trace.path.clone(),
        id: spec.id.clone(),
        policy: cfg.agent.policy,
        steps,
        reproduced: divergence.is_none() && final_hash == recorded_hash,
        final_hash,
        recorded_hash: recorded_hash.clone(),
        result,
        divergence,
        config: cfg.clone(),
    };
    match r {
        Ok((result, agent)) => {
            if i < trace.steps.len() {
                let d = Divergence {
                    episode: spec.id.clone(),
                    step: i as u32,
                    kind: "length".into(),
                    recorded: Value::from(format!("{} steps", trace.steps.len())),
                    now: Value::from(format!("the agent stopped after {i} steps")),
                    differing_fields: Vec::new(),
                };
                return Ok(mk(i as u32, agent.hash_hex(), None, Some(d)));
            }
            Ok(mk(i as u32, agent.hash_hex(), Some(result), None))
        }
        Err(e) => match e.divergence() {
            Some(d) => Ok(mk(i as u32, last_hash, None, Some(d.clone()))),
            None => Err(TraceError::Invalid { path: trace.path.clone(), message: format!("replay failed: {e}") }),
        },
    }
}

/// Seeds of the simulated components of an episode, for the header.
fn seeds(cfg: &RunConfig, spec: &EpisodeSpec) -> BTreeMap<String, u64> {
    let mut s = BTreeMap::new();
    s.insert("run".into(), cfg.seed);
    s.insert("scene".into(), spec.scene_seed);
    for c in ["vlm", "detector", "segmenter"] {
        s.insert(c.into(), component_seed(cfg, &spec.id, c));
    }
    s
}

pub fn header(cfg: &RunConfig, prompts: &Prompts, spec: &EpisodeSpec) -> Header {
    Header {
        format: "histnav-trace".into(),
        format_version: FORMAT_VERSION,
        key_schema: KEY_SCHEMA,
        histnav_version: env!("CARGO_PKG_VERSION").into(),
        git_revision: option_env!("HISTNAV_GIT_REVISION").unwrap_or("unknown").into(),
        episode: spec.clone(),
        config: cfg.clone(),
        prompts: prompts.clone(),
        seeds: seeds(cfg, spec),
    }
}

/// Records one builtin episode into `path`. With `old`, this is fill mode: answers the old
/// trace holds are served from it, only misses call the (simulated) oracles; the new trace
/// holds both. Returns the result and how many requests went live.
pub fn record_builtin(
    cfg: &RunConfig,
    prompts: &Arc<Prompts>,
    spec: &EpisodeSpec,
    path: &Path,
    old: Option<&Trace>,
) -> Result<(EpisodeResult, Artifacts, u32), RunError> {
    let writer = TraceWriter::create(path, &header(cfg, prompts, spec))?;
    let rec = Recorder::new(writer);
    let (env, scene) = builtin_env(cfg, spec);
    let mut true_path = vec![spec.start];
    let mut env = RecordingEnv { inner: env, rec: &rec };
    let mut o = SimOracles::new(cfg, &spec.id)?;
    let step = AtomicU32::new(0);
    let answers = old.map(|t| Answers::new(t, &step));
    // Fill mode serves recorded answers first; plain recording calls live directly.
    let (mut fv, mut fd, mut fs, mut fp) = (None, None, None, None);
    let (vlm_inner, det_inner, seg_inner, pn_inner): (
        &mut dyn Vlm,
        &mut dyn Detector,
        &mut dyn Segmenter,
        Option<&mut dyn PointNavPolicy>,
    ) = match &answers {
        Some(a) => {
            let (vlm_model, det_id, seg_id) = (o.vlm.model().to_string(), o.detector.id().to_string(), o.segmenter.id().to_string());
            let pn = o.pointnav.as_deref_mut().map(|live| {
                let id = live.id().to_string();
                fp.insert(ReplayPointNav { answers: a, live: Some(live), id, misses: 0 }) as &mut dyn PointNavPolicy
            });
            (
                fv.insert(ReplayVlm { answers: a, live: Some(o.vlm.as_mut()), model: vlm_model, misses: 0 }),
                fd.insert(ReplayDetector { answers: a, live: Some(o.detector.as_mut()), id: det_id, misses: 0 }),
                fs.insert(ReplaySegmenter { answers: a, live: Some(o.segmenter.as_mut()), id: seg_id, misses: 0 }),
                pn,
            )
        }
        None => {
            (o.vlm.as_mut(), o.detector.as_mut(), o.segmenter.as_mut(), o.pointnav.as_deref_mut().map(|p| p as &mut dyn PointNavPolicy))
        }
    };
    let mut vlm = RecordingVlm { inner: vlm_inner, rec: &rec };
    let mut det = RecordingDetector { inner: det_inner, rec: &rec };
    let mut seg = RecordingSegmenter { inner: seg_inner, rec: &rec };
    let mut pn = pn_inner.map(|inner| RecordingPointNav { inner, rec: &rec });
    let oracles = Oracles {
        vlm: if cfg.agent.policy.uses_vlm() { Some(&mut vlm) } else { None },
        detector: &mut det,
        segmenter: &mut seg,
        pointnav: pn.as_mut().map(|p| p as &mut dyn PointNavPolicy),
    };
    let r = drive(cfg, prompts, spec, &mut env, oracles, |s, p| {
        true_path.push(p);
        rec.write(|w| w.step_record(s));
        Ok(())
    });
    let measures = env.measures();
    true_path.push(env.true_pose());
    drop((vlm, det, seg, pn, env));
    let misses = fv.as_ref().map_or(0, |v| v.misses)
        + fd.as_ref().map_or(0, |v| v.misses)
        + fs.as_ref().map_or(0, |v| v.misses)
        + fp.as_ref().map_or(0, |v| v.misses);
    let (writer, write_error) = rec.into_writer();
    let footer = match &r {
        Ok((result, agent)) => Footer {
            complete: write_error.is_none(),
            steps: result.steps,
            final_hash: agent.hash_hex(),
            result: Some(result.clone()),
            measures: Some(measures),
            error: write_error.as_ref().map(|e| e.to_string()),
        },
        Err(e) => Footer {
            complete: false,
            steps: measures.steps,
            final_hash: String::new(),
            result: None,
            measures: None,
            error: Some(e.to_string()),
        },
    };
    writer.finish(&footer)?;
    if let Some(e) = write_error {
        return Err(e.into());
    }
    let (result, agent) = r?;
    Ok((result, Artifacts { true_path, agent, scene, start: spec.start }, misses))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trace::reader::read_trace;

    fn shipped() -> Trace {
        read_trace(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/traces/builtin-2024-0010.full.mcap"))).unwrap()
    }

    #[test]
    fn a_key_recorded_twice_is_served_in_recorded_order() {
        // A call that failed and was asked again (the memo keeps only answers): the first
        // ask gets the failure, every later one the answer, as in the recording.
        let mut t = shipped();
        let i = t.oracles.iter().position(|m| m.oracle == "vlm" && m.response.is_some()).unwrap();
        let mut failed = t.oracles[i].clone();
        failed.response = None;
        failed.error = Some("VLM at http://x: timed out".into());
        t.oracles.insert(i, failed);
        let step = AtomicU32::new(0);
        let answers = Answers::new(&t, &step);
        let fields = t.oracles[i].request.clone();
        assert_eq!(answers.lookup(&fields).unwrap().unwrap_err(), "VLM at http://x: timed out");
        let reply = answers.lookup(&fields).unwrap().unwrap();
        assert_eq!(Some(reply), t.blob(t.oracles[i + 1].response.as_ref().unwrap()));
        assert!(answers.lookup(&fields).unwrap().is_ok());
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
        tx.send((0, Err("blob x is missing".to_string()))).unwrap();
        let mut env = ReplayEnv::new(&t, &step).unwrap().prefetched(rx);
        assert!(matches!(env.observation(0), Err(EnvError::Failed(m)) if m.contains("missing")));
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
