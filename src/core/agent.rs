//! The agent: phases initialization (360° turn) → exploration → goal navigation → stop.
//!
//! [`Agent::step`] is the whole per-step decision: fed one observation and the oracles'
//! answers, it updates the maps, asks the VLM for direction scores (paper §II-B), projects
//! them onto the value map, checks detections (§II-D), picks a frontier or a waypoint,
//! asks the point navigator for an action, applies the history fallback (§II-C), and
//! returns a [`StepRecord`] with the state hash. It performs no I/O of its own, reads no
//! clock and no environment variable, and uses portable math: given the same observations
//! and oracle answers it makes the same decisions, bit for bit, on any machine.
//!
//! Policies: `full` (the paper), `no-history` (history removed from the prompt, fallback
//! and flip-flop commitment disabled: the paper's ablation), `fbe` (frontier-based
//! exploration: nearest frontier, no VLM, detections approached without verification).

use crate::core::approach::{self, ApproachConfig};
use crate::core::frontier::{self, FrontierConfig, Frontiers};
use crate::core::grid::{ChangeLog, MapGeometry};
use crate::core::history::{self, ActionHistory, FlipFlop};
use crate::core::navigator::{GeometricNavigator, NavOutcome, NavigatorConfig, Planner};
use crate::core::obstacle_map::{ObstacleConfig, ObstacleMap};
use crate::core::prompt::Prompts;
use crate::core::value_map::{ValueMap, ValueMapConfig};
use crate::math::{atan2, cos, sin, wrap_angle, Pose2, PI};
use crate::oracle::detector::Detection;
use crate::oracle::env::{CameraSpec, Frame, Observation};
use crate::oracle::pointnav::{PointNavPolicy, PointNavRequest};
use crate::oracle::vlm::parse::{parse_scores, parse_verify, ParseStatus, Scores};
use crate::oracle::vlm::{SamplingParams, VlmError, VlmReply, VlmRequest, VlmTask};
use crate::oracle::{OracleError, Oracles};
use crate::task::action::Action;
use crate::task::Category;
use serde::{Deserialize, Serialize};
use sha2::Digest;
use std::fmt;
use std::str::FromStr;
use std::sync::Arc;

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Policy {
    Full,
    NoHistory,
    Fbe,
}

impl Policy {
    pub fn as_str(self) -> &'static str {
        match self {
            Policy::Full => "full",
            Policy::NoHistory => "no-history",
            Policy::Fbe => "fbe",
        }
    }
    pub fn uses_vlm(self) -> bool {
        !matches!(self, Policy::Fbe)
    }
    pub fn uses_history(self) -> bool {
        matches!(self, Policy::Full)
    }
}

impl fmt::Display for Policy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Policy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "full" => Ok(Policy::Full),
            "no-history" => Ok(Policy::NoHistory),
            "fbe" => Ok(Policy::Fbe),
            _ => Err(format!("unknown policy `{s}` (expected full, no-history or fbe)")),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentConfig {
    pub policy: Policy,
    pub map: MapGeometry,
    pub obstacle: ObstacleConfig,
    pub frontier: FrontierConfig,
    pub value_map: ValueMapConfig,
    pub navigator: NavigatorConfig,
    pub approach: ApproachConfig,
    /// N: actions in each prompt.
    pub history_len: usize,
    /// Turns of the initial 360° rotation (12 × 30°).
    pub init_turns: u32,
    /// Steps the agent keeps its target after a frontier flip-flop.
    pub flip_flop_commit_steps: u32,
    /// Frontier values within this of each other tie (→ the geodesic-nearer one).
    pub value_tie: f32,
    pub sampling: SamplingParams,
    /// What a failed VLM call does: stop the episode (default) or skip that query.
    #[serde(default, skip_serializing_if = "OnVlmError::is_stop")]
    pub on_vlm_error: OnVlmError,
    /// Navigate with the learned PointNav policy oracle (`--pointnav onnx:PATH`, the
    /// paper's VER) instead of the geometric navigator.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub learned_pointnav: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OnVlmError {
    #[default]
    Stop,
    Skip,
}

impl OnVlmError {
    fn is_stop(&self) -> bool {
        *self == OnVlmError::Stop
    }
}

impl Default for AgentConfig {
    fn default() -> Self {
        AgentConfig {
            policy: Policy::Full,
            map: MapGeometry::default(),
            obstacle: ObstacleConfig::default(),
            frontier: FrontierConfig::default(),
            value_map: ValueMapConfig::default(),
            navigator: NavigatorConfig::default(),
            approach: ApproachConfig::default(),
            history_len: 10,
            init_turns: 12,
            flip_flop_commit_steps: 10,
            value_tie: 0.02,
            sampling: SamplingParams::default(),
            on_vlm_error: OnVlmError::Stop,
            learned_pointnav: false,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    Initialization,
    Exploration,
    GoalNavigation,
    Done,
}

/// Why the fallback replaced the navigator's action.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FallbackEvent {
    pub rule: String,
    pub reason: String,
    pub replaced: Action,
}

/// One VLM exchange, as the agent saw it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VlmExchange {
    pub task: String,
    pub reply: String,
    pub status: Option<ParseStatus>,
    pub scores: Option<Scores>,
    pub answer: Option<bool>,
    /// The failure, when the VLM call failed and `--on-vlm-error skip` went on without it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// Everything decided in one step, plus the state hash after it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    pub step: u32,
    pub phase: Phase,
    pub action: Action,
    pub collided: bool,
    pub goal: Option<[f64; 2]>,
    pub frontier: Option<u32>,
    pub frontiers: u32,
    pub vlm: Vec<VlmExchange>,
    pub detection: Option<Detection>,
    pub fallback: Option<FallbackEvent>,
    /// sha256 chain link after this step (hex).
    pub hash: String,
}

#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error("step {step}: {source}")]
    Oracle { step: u32, source: OracleError },
    #[error("the agent was stepped after it stopped")]
    Finished,
}

/// Steps before an object whose verification was unparseable is asked about again.
const UNSURE_RETRY_STEPS: u32 = 10;

/// The learned policy's recurrent state, held here so the policy itself stays stateless
/// (and a recorded answer carries everything the next request needs).
#[derive(Default)]
struct LearnedNavState {
    hidden: Vec<f32>,
    prev: Option<Action>,
    goal: Option<(f64, f64)>,
}

/// A goal this far from the last one starts the policy afresh (VLFM resets VER likewise).
const LEARNED_GOAL_RESET_M: f64 = 0.1;

struct ApproachState {
    points: Vec<(f64, f64)>,
    centroid: (f64, f64),
    waypoints: Vec<(f64, f64)>,
    next: usize,
    started: u32,
}

/// The canonical, hashed part of a step (keys in sorted order, DESIGN.md §2).
#[derive(Serialize)]
struct StepDigest<'a> {
    action: Action,
    collided: bool,
    detection: &'a Option<Detection>,
    fallback: &'a Option<FallbackEvent>,
    frontier: Option<u32>,
    frontiers: u32,
    goal: Option<[f64; 2]>,
    phase: Phase,
    pose: [f64; 3],
    step: u32,
    vlm: &'a [VlmExchange],
}

pub struct Agent {
    pub cfg: AgentConfig,
    pub target: Category,
    pub cam: CameraSpec,
    prompts: Arc<Prompts>,
    pub map: ObstacleMap,
    pub frontiers: Frontiers,
    pub values: ValueMap,
    planner: Planner,
    navigator: GeometricNavigator,
    pub history: ActionHistory,
    flip: FlipFlop,
    commit_until: u32,
    current: Option<u32>,
    phase: Phase,
    init_left: u32,
    explore_from: usize,
    pose: Pose2,
    last: Option<(Action, Pose2)>,
    rejected: Vec<(f64, f64)>,
    /// Objects whose verification reply had no yes/no, with the step to ask again.
    unsure: Vec<((f64, f64), u32)>,
    exhausted: Vec<(f64, f64)>,
    approach: Option<ApproachState>,
    learned: LearnedNavState,
    /// Scratch buffers kept between steps (the plan's targets, the ranked candidates, the
    /// step digest's encoding), so the per-step decision allocates no map-sized work.
    targets: Vec<u32>,
    candidates: Vec<(std::cmp::Reverse<i64>, u32)>,
    digest_buf: Vec<u8>,
    log: ChangeLog,
    hash: [u8; 32],
    step: u32,
    /// The object points of the current approach, kept for pictures.
    pub object_points: Vec<(f64, f64)>,
}

impl Agent {
    pub fn new(cfg: AgentConfig, target: Category, cam: CameraSpec, prompts: Arc<Prompts>) -> Agent {
        let geo = cfg.map;
        let mut hash = [0u8; 32];
        // The chain starts from the configuration, so a config change shows in every link.
        let mut h = sha2::Sha256::new();
        h.update(rmp_serde::to_vec_named(&(&cfg, target, cam)).unwrap_or_default());
        hash.copy_from_slice(&h.finalize());
        Agent {
            map: ObstacleMap::new(geo, cfg.obstacle),
            frontiers: Frontiers::new(geo, cfg.frontier),
            values: ValueMap::new(geo, cfg.value_map),
            planner: Planner::new(geo.cells()),
            navigator: GeometricNavigator { cfg: cfg.navigator },
            init_left: cfg.init_turns,
            cfg,
            target,
            cam,
            prompts,
            history: ActionHistory::default(),
            flip: FlipFlop::default(),
            commit_until: 0,
            current: None,
            phase: Phase::Initialization,
            explore_from: 0,
            pose: Pose2::default(),
            last: None,
            rejected: Vec::new(),
            unsure: Vec::new(),
            exhausted: Vec::new(),
            approach: None,
            learned: LearnedNavState::default(),
            targets: Vec::new(),
            candidates: Vec::new(),
            digest_buf: Vec::new(),
            log: ChangeLog::default(),
            hash,
            step: 0,
            object_points: Vec::new(),
        }
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }
    pub fn hash_hex(&self) -> String {
        hex::encode(self.hash)
    }
    pub fn pose(&self) -> Pose2 {
        self.pose
    }

    /// One decision. Oracle failures surface as errors; nothing is half-applied to the
    /// hash chain.
    pub fn step(&mut self, obs: &Observation, oracles: &mut Oracles<'_>) -> Result<StepRecord, AgentError> {
        if self.phase == Phase::Done {
            return Err(AgentError::Finished);
        }
        let step = self.step;
        let oerr = |source: OracleError| AgentError::Oracle { step, source };
        self.pose = obs.odometry;
        let frame = &obs.frame;

        // 1. What the last action did.
        let mut collided = false;
        if let Some((a, before)) = self.last {
            if a == Action::MoveForward {
                let moved = before.dist(&self.pose);
                collided = moved < 0.2;
                // Stuck, or sliding along something three forward moves running: whatever
                // is just ahead blocks the way, even if depth did not show it.
                let recent_slides =
                    self.history.records.iter().rev().take(4).filter(|r| r.action == Action::MoveForward && r.collided).count();
                if moved < 0.05 || (collided && recent_slides >= 2) {
                    self.mark_blocked_ahead();
                }
            }
            self.history.push(a, collided);
        } else {
            self.map.mark_free_disc(self.pose.x, self.pose.y, self.cfg.obstacle.agent_radius, &mut self.log);
        }

        // 2. Maps.
        self.map.update(frame, &self.cam, &self.pose, &mut self.log);
        let dirty = self.map.dirty.unwrap_or_else(|| self.map.geo.rect_around(self.pose.x, self.pose.y, 1.0));
        self.frontiers.update(&self.map, dirty);

        // 3. VLM direction scores → value map.
        let mut vlm_log = Vec::new();
        let policy = self.cfg.policy;
        if policy.uses_vlm() && matches!(self.phase, Phase::Initialization | Phase::Exploration) {
            if let Some(vlm) = oracles.vlm.as_deref_mut() {
                let with_history = policy.uses_history();
                let n = self.cfg.history_len;
                let prompt = self.prompts.render_action_scores(self.target, with_history.then_some((&self.history, n)));
                let task = VlmTask::ActionScores {
                    target: self.target,
                    history: if with_history { self.history.last(n).iter().map(|r| r.action).collect() } else { Vec::new() },
                };
                let req = VlmRequest {
                    model: vlm.model().to_string(),
                    task,
                    prompt,
                    template_sha256: self.prompts.action_scores.sha256.clone(),
                    image: Arc::clone(frame),
                    params: self.cfg.sampling,
                };
                match self.vlm_answer(vlm.query(&req), step)? {
                    Ok(reply) => {
                        let parsed = parse_scores(&reply.text);
                        tracing::debug!(target: "histnav::agent", step, status = ?parsed.status, reply = %reply.text.replace('\n', " | "), "vlm action scores");
                        self.project_scores(&parsed.scores);
                        vlm_log.push(VlmExchange {
                            task: "action_scores".into(),
                            reply: reply.text,
                            status: Some(parsed.status),
                            scores: Some(parsed.scores),
                            answer: None,
                            error: None,
                        });
                    }
                    // --on-vlm-error skip: this step goes on without VLM guidance.
                    Err(error) => vlm_log.push(VlmExchange {
                        task: "action_scores".into(),
                        reply: String::new(),
                        status: None,
                        scores: None,
                        answer: None,
                        error: Some(error),
                    }),
                }
            }
        }

        // 4. Detection → verification → segmentation → waypoints.
        let mut detection = None;
        if self.phase != Phase::GoalNavigation {
            let dets = oracles.detector.detect(frame).map_err(oerr)?;
            let best = dets
                .iter()
                .filter(|d| d.category == self.target && d.confidence > self.cfg.approach.detection_threshold)
                .max_by(|a, b| a.confidence.total_cmp(&b.confidence).then(b.bbox[0].total_cmp(&a.bbox[0])))
                .copied();
            if let Some(det) = best {
                let rough =
                    approach::backproject(frame, &self.cam, &self.pose, &approach::box_mask(frame.width, frame.height, det.bbox), 200);
                let centroid = centroid(&rough);
                let known_bad = centroid.is_none_or(|c| {
                    self.rejected.iter().any(|r| dist2(*r, c) < 0.75 * 0.75)
                        || self.unsure.iter().any(|&(u, until)| step < until && dist2(u, c) < 0.75 * 0.75)
                });
                if !known_bad {
                    let centroid = centroid.expect("checked above");
                    detection = Some(det);
                    let verified = match (policy.uses_vlm(), oracles.vlm.as_deref_mut()) {
                        (true, Some(vlm)) => {
                            let prompt = self.prompts.verify.render(self.target, None);
                            let req = VlmRequest {
                                model: vlm.model().to_string(),
                                task: VlmTask::Verify { target: self.target, bbox: det.bbox },
                                prompt,
                                template_sha256: self.prompts.verify.sha256.clone(),
                                image: Arc::clone(frame),
                                params: self.cfg.sampling,
                            };
                            match self.vlm_answer(vlm.query(&req), step)? {
                                Ok(reply) => {
                                    let answer = parse_verify(&reply.text).answer;
                                    tracing::debug!(target: "histnav::agent", step, ?answer, reply = %reply.text.replace('\n', " | "), "vlm verify");
                                    vlm_log.push(VlmExchange {
                                        task: "verify".into(),
                                        reply: reply.text,
                                        status: None,
                                        scores: None,
                                        answer,
                                        error: None,
                                    });
                                    answer
                                }
                                // Skipped: no answer, so the object is asked about again later.
                                Err(error) => {
                                    vlm_log.push(VlmExchange {
                                        task: "verify".into(),
                                        reply: String::new(),
                                        status: None,
                                        scores: None,
                                        answer: None,
                                        error: Some(error),
                                    });
                                    None
                                }
                            }
                        }
                        _ => Some(true),
                    };
                    if verified == Some(true) {
                        let mask = if policy.uses_vlm() {
                            oracles.segmenter.segment(frame, det.bbox).map_err(oerr)?
                        } else {
                            approach::box_mask(frame.width, frame.height, det.bbox)
                        };
                        let mut points = approach::backproject(frame, &self.cam, &self.pose, &mask, 400);
                        if points.is_empty() {
                            points = rough;
                        }
                        let (wps, _) = approach::waypoints(&points, &self.map, &self.values, &self.cfg.approach);
                        self.object_points = points.clone();
                        self.approach = Some(ApproachState { points, centroid, waypoints: wps, next: 0, started: step });
                        self.phase = Phase::GoalNavigation;
                    } else if verified == Some(false) {
                        self.rejected.push(centroid);
                    } else {
                        // No yes/no in the reply: not a rejection; ask again after a while.
                        self.unsure.push((centroid, step + UNSURE_RETRY_STEPS));
                    }
                }
            }
        }

        // 5. Plan from here, once, for everything below: to every frontier while
        // exploring, to the waypoints while approaching (the search stops when all of
        // them are settled). The initial turn needs no plan.
        let init_turning = self.phase == Phase::Initialization && self.init_left > 0;
        if let (false, Some(s)) = (init_turning, self.map.geo.cell(self.pose.x, self.pose.y)) {
            let mut targets = std::mem::take(&mut self.targets);
            targets.clear();
            targets.extend(self.frontiers.list.iter().map(|f| f.cell));
            if let Some(st) = &self.approach {
                targets.extend(st.waypoints.iter().filter_map(|&(x, y)| self.map.geo.cell(x, y)).map(|c| c as u32));
            }
            self.planner.plan(&self.map, s, self.cfg.navigator.margin_cells, &targets);
            self.targets = targets;
        }

        // 6. Act by phase.
        let mut goal = None;
        let mut frontier = None;
        let mut fallback = None;
        if self.phase == Phase::Initialization {
            if self.init_left > 0 {
                self.init_left -= 1;
            } else {
                self.enter_exploration();
            }
        }
        let pn = &mut oracles.pointnav;
        let action = match self.phase {
            Phase::Initialization => Action::TurnLeft,
            Phase::GoalNavigation => match self.approach_action(frame, pn, &mut goal).map_err(oerr)? {
                Some(a) => a,
                None => {
                    self.enter_exploration();
                    self.explore_action(step, frame, pn, &mut goal, &mut frontier, &mut fallback).map_err(oerr)?
                }
            },
            Phase::Exploration => self.explore_action(step, frame, pn, &mut goal, &mut frontier, &mut fallback).map_err(oerr)?,
            Phase::Done => Action::Stop,
        };
        if action == Action::Stop {
            self.phase = Phase::Done;
        }

        // 7. Record and hash.
        let record_phase = self.phase;
        let frontiers = self.frontiers.list.len() as u32;
        let digest = StepDigest {
            action,
            collided,
            detection: &detection,
            fallback: &fallback,
            frontier,
            frontiers,
            goal,
            phase: record_phase,
            pose: [self.pose.x, self.pose.y, self.pose.yaw],
            step,
            vlm: &vlm_log,
        };
        let mut h = sha2::Sha256::new();
        h.update(self.hash);
        self.digest_buf.clear();
        // Writing plain data into a Vec does not fail; if it ever did, the link hashes an
        // empty digest (as before), never panics.
        if rmp_serde::encode::write_named(&mut self.digest_buf, &digest).is_err() {
            self.digest_buf.clear();
        }
        h.update(&self.digest_buf);
        h.update(&self.log.bytes);
        self.hash.copy_from_slice(&h.finalize());
        self.log.clear();
        self.last = Some((action, self.pose));
        self.step += 1;
        tracing::debug!(target: "histnav::agent", step, ?action, phase = ?record_phase, ?frontier, ?goal, fallback = fallback.is_some(), "step");
        Ok(StepRecord {
            step,
            phase: record_phase,
            action,
            collided,
            goal,
            frontier,
            frontiers,
            vlm: vlm_log,
            detection,
            fallback,
            hash: self.hash_hex(),
        })
    }

    /// A VLM result under the error policy: Ok(Ok(reply)), Ok(Err(message)) when the
    /// failure is skipped, Err when it stops the episode. A replay divergence always stops.
    fn vlm_answer(&self, r: Result<VlmReply, VlmError>, step: u32) -> Result<Result<VlmReply, String>, AgentError> {
        match r {
            Ok(reply) => Ok(Ok(reply)),
            Err(e @ VlmError::Divergence(_)) => Err(AgentError::Oracle { step, source: e.into() }),
            Err(e) if self.cfg.on_vlm_error == OnVlmError::Skip => {
                tracing::warn!(target: "histnav::agent", step, "VLM failed, step continues without it: {e}");
                Ok(Err(e.to_string()))
            }
            Err(e) => Err(AgentError::Oracle { step, source: e.into() }),
        }
    }

    fn enter_exploration(&mut self) {
        self.phase = Phase::Exploration;
        self.explore_from = self.history.records.len();
        self.approach = None;
    }

    fn project_scores(&mut self, s: &Scores) {
        let (x, y, yaw) = (self.pose.x, self.pose.y, self.pose.yaw);
        let fov = crate::math::deg(self.cam.hfov_deg) as f32;
        if let Some(v) = s.go_forward {
            self.values.project_cone(&self.map.cone, fov, v as f32, &mut self.log);
        }
        for (score, offset) in [(s.go_backward, PI), (s.turn_left, PI / 2.0), (s.turn_right, -PI / 2.0)] {
            if let Some(v) = score {
                self.values.project_sector(x, y, yaw, offset, v as f32, &mut self.log);
            }
        }
    }

    /// A forward move that did not move: the cells just ahead are blocked.
    fn mark_blocked_ahead(&mut self) {
        let (s, c) = (sin(self.pose.yaw), cos(self.pose.yaw));
        let ahead = self.cfg.obstacle.agent_radius + 0.07;
        for k in -2..=2 {
            let lat = k as f64 * 0.05;
            let (x, y) = (self.pose.x + c * ahead - s * lat, self.pose.y + s * ahead + c * lat);
            if let Some(idx) = self.map.geo.cell(x, y) {
                self.map.add_obstacle(idx, &mut self.log);
            }
        }
    }

    /// Whether repeating a forward move is still valid here: the last action did not
    /// collide, and the next 0.3 m ahead are free of obstacles and the agent-radius margin
    /// ends within the first 0.1 m (the agent may stand in it, but must be leaving it).
    fn forward_is_valid(&self) -> bool {
        if self.history.records.last().is_some_and(|r| r.collided) {
            return false;
        }
        let (s, c) = (sin(self.pose.yaw), cos(self.pose.yaw));
        [0.1, 0.2, 0.3].iter().all(|&d| {
            self.map
                .geo
                .cell(self.pose.x + c * d, self.pose.y + s * d)
                .is_some_and(|i| !self.map.is_obstacle(i) && (d < 0.15 || !self.map.is_inflated(i)))
        })
    }

    /// The best reachable frontier for the policy ([`frontier::rank`]'s order); None when
    /// exploration is over. Values come first: the frontiers are grouped by value bucket,
    /// best first, and the planner is asked for the nearest reachable frontier of a group
    /// — so the search stops at the best group's nearest member instead of settling every
    /// frontier.
    fn choose_frontier(&mut self) -> Option<(u32, (f64, f64))> {
        let uses_vlm = self.cfg.policy.uses_vlm();
        let tie = self.cfg.value_tie;
        // Scratch buffers kept between steps: ranking allocates nothing.
        let mut ranked = std::mem::take(&mut self.candidates);
        let mut group = std::mem::take(&mut self.targets);
        ranked.clear();
        ranked.extend(self.frontiers.list.iter().filter(|f| !self.exhausted.iter().any(|e| dist2(*e, (f.x, f.y)) < 0.4 * 0.4)).map(|f| {
            let value = uses_vlm.then(|| self.values.value_around(f.x, f.y));
            (std::cmp::Reverse(frontier::value_key(value, tie)), f.cell)
        }));
        ranked.sort_unstable();
        let mut choice = None;
        for run in ranked.chunk_by(|a, b| a.0 == b.0) {
            group.clear();
            group.extend(run.iter().map(|&(_, cell)| cell));
            if let Some(cell) = self.planner.nearest(&group) {
                choice = self.frontiers.list.iter().find(|f| f.cell == cell).map(|f| (f.cell, (f.x, f.y)));
                break;
            }
        }
        self.candidates = ranked;
        self.targets = group;
        choice
    }

    fn explore_action(
        &mut self,
        step: u32,
        frame: &Arc<Frame>,
        pn: &mut Option<&mut dyn PointNavPolicy>,
        goal: &mut Option<[f64; 2]>,
        frontier: &mut Option<u32>,
        fallback: &mut Option<FallbackEvent>,
    ) -> Result<Action, OracleError> {
        for _attempt in 0..4 {
            let mut choice = self.choose_frontier();
            // Commitment after a flip-flop: keep the current target while it exists.
            if step < self.commit_until {
                if let Some(cur) = self.current {
                    if let Some(f) = self.frontiers.list.iter().find(|f| f.cell == cur) {
                        if self.planner.cost_m(f.cell as usize, self.map.geo.cell_m).is_some() {
                            choice = Some((f.cell, (f.x, f.y)));
                        }
                    }
                }
            }
            let Some((cell, (gx, gy))) = choice else {
                return Ok(Action::Stop);
            };
            let flip_flop = self.cfg.policy.uses_history() && self.flip.observe(cell);
            if flip_flop {
                self.commit_until = step + self.cfg.flip_flop_commit_steps;
            }
            self.current = Some(cell);
            *goal = Some([gx, gy]);
            *frontier = Some(cell);
            let nav = self.navigate(frame, pn, (gx, gy))?;
            let action = match nav {
                NavOutcome::Act { action } => action,
                NavOutcome::Reached | NavOutcome::Unreachable => {
                    // Standing on a frontier that does not go away: never pick it again.
                    self.exhausted.push((gx, gy));
                    continue;
                }
            };
            if self.cfg.policy.uses_history() {
                let check = history::check(&self.history.records[self.explore_from.min(self.history.records.len())..]);
                let (rule, reason) = if flip_flop {
                    (Some("frontier_flip_flop"), "the exploration target alternated between two frontiers (A, B, A, B)".to_string())
                } else if check.oscillating {
                    (Some("action_history"), check.reason.clone())
                } else {
                    (None, String::new())
                };
                if let Some(rule) = rule {
                    if check.fallback == Some(Action::MoveForward) && action != Action::MoveForward && self.forward_is_valid() {
                        *fallback = Some(FallbackEvent { rule: rule.into(), reason, replaced: action });
                        return Ok(Action::MoveForward);
                    }
                }
            }
            return Ok(action);
        }
        Ok(Action::TurnLeft)
    }

    /// One navigator decision toward `goal`: the geometric navigator, or with
    /// `learned_pointnav` the policy oracle. Whether the goal is reached or reachable is
    /// judged on the map either way; a policy's stop counts as reached.
    fn navigate(
        &mut self,
        frame: &Arc<Frame>,
        pn: &mut Option<&mut dyn PointNavPolicy>,
        goal: (f64, f64),
    ) -> Result<NavOutcome, OracleError> {
        if !self.cfg.learned_pointnav {
            return Ok(self.navigator.step(&self.map, &mut self.planner, &self.pose, goal));
        }
        let policy = pn
            .as_deref_mut()
            .ok_or_else(|| OracleError::Unavailable("the agent is configured for a learned PointNav policy, but none was given".into()))?;
        let (dx, dy) = (goal.0 - self.pose.x, goal.1 - self.pose.y);
        let rho = (dx * dx + dy * dy).sqrt();
        if rho <= self.cfg.navigator.goal_tolerance_m {
            return Ok(NavOutcome::Reached);
        }
        let reachable = self.map.geo.cell(goal.0, goal.1).is_some_and(|c| self.planner.cost_m(c, self.map.geo.cell_m).is_some());
        if !reachable {
            return Ok(NavOutcome::Unreachable);
        }
        let st = &mut self.learned;
        if st.goal.is_none_or(|g| dist2(g, goal) > LEARNED_GOAL_RESET_M * LEARNED_GOAL_RESET_M) {
            *st = LearnedNavState { goal: Some(goal), ..Default::default() };
        }
        let theta = wrap_angle(atan2(dy, dx) - self.pose.yaw);
        let req = PointNavRequest {
            frame,
            rho: rho as f32,
            theta: theta as f32,
            hidden: &st.hidden,
            prev_action: st.prev.unwrap_or(Action::Stop),
            not_done: st.prev.is_some(),
        };
        let answer = policy.act(&req)?;
        if answer.action == Action::Stop {
            *st = LearnedNavState::default();
            return Ok(NavOutcome::Reached);
        }
        st.hidden = answer.hidden;
        st.prev = Some(answer.action);
        Ok(NavOutcome::Act { action: answer.action })
    }

    /// The approach action, or None to give up on this object.
    fn approach_action(
        &mut self,
        frame: &Arc<Frame>,
        pn: &mut Option<&mut dyn PointNavPolicy>,
        goal: &mut Option<[f64; 2]>,
    ) -> Result<Option<Action>, OracleError> {
        let step = self.step;
        let cfg = self.cfg.approach;
        let (x, y) = (self.pose.x, self.pose.y);
        let Some(st) = self.approach.as_mut() else { return Ok(None) };
        let d = approach::distance_to(&st.points, x, y);
        if d <= cfg.stop_m {
            return Ok(Some(Action::Stop));
        }
        let give_up = |agent: &mut Agent| {
            if let Some(st) = agent.approach.take() {
                agent.rejected.push(st.centroid);
            }
            None
        };
        if step.saturating_sub(st.started) > cfg.max_steps {
            return Ok(give_up(self));
        }
        loop {
            let Some(st) = self.approach.as_mut() else { return Ok(None) };
            let Some(&wp) = st.waypoints.get(st.next) else {
                // Every waypoint visited: inside the success radius by our estimate → stop.
                return Ok(if d <= 1.0 { Some(Action::Stop) } else { give_up(self) });
            };
            *goal = Some([wp.0, wp.1]);
            match self.navigate(frame, pn, wp)? {
                NavOutcome::Act { action } => return Ok(Some(action)),
                NavOutcome::Reached | NavOutcome::Unreachable => {
                    if let Some(st) = self.approach.as_mut() {
                        st.next += 1;
                    }
                }
            }
        }
    }
}

fn dist2(a: (f64, f64), b: (f64, f64)) -> f64 {
    (a.0 - b.0) * (a.0 - b.0) + (a.1 - b.1) * (a.1 - b.1)
}

fn centroid(p: &[(f64, f64)]) -> Option<(f64, f64)> {
    if p.is_empty() {
        return None;
    }
    let n = p.len() as f64;
    Some((p.iter().map(|q| q.0).sum::<f64>() / n, p.iter().map(|q| q.1).sum::<f64>() / n))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::config::RunConfig;
    use crate::eval::episodes::generate;
    use crate::oracle::env::Env;
    use crate::run::builtin::builtin_env;
    use crate::run::oracles::OracleSet;

    /// The lazy frontier choice (a value bucket at a time, [`Planner::nearest`] in it) is
    /// the reference order's [`frontier::rank`] over every reachable frontier with its
    /// finished-search cost, step after step of real episodes.
    #[test]
    fn the_lazy_choice_is_the_reference_ranking() {
        let prompts = Arc::new(Prompts::default());
        let mut compared = 0;
        for policy in [Policy::Full, Policy::Fbe] {
            let mut cfg = RunConfig::new(policy, CameraSpec::with_resolution(96, 72), &prompts, 0);
            cfg.agent.map.size = 400;
            for spec in generate(3, 7).episodes {
                let (mut env, _) = builtin_env(&cfg, &spec);
                let mut o = OracleSet::new(&cfg, &spec.id).unwrap();
                let mut oracles = o.borrow(&cfg);
                let mut agent = Agent::new(cfg.agent.clone(), spec.target, cfg.camera, prompts.clone());
                let mut obs = env.reset().unwrap();
                for _ in 0..150 {
                    let rec = agent.step(&obs, &mut oracles).unwrap();
                    if agent.phase == Phase::Exploration && agent.planner.region.is_some() {
                        let lazy = agent.choose_frontier().map(|c| c.0);
                        let uses_vlm = agent.cfg.policy.uses_vlm();
                        let frontiers: Vec<_> = agent
                            .frontiers
                            .list
                            .iter()
                            .filter(|f| !agent.exhausted.iter().any(|e| dist2(*e, (f.x, f.y)) < 0.4 * 0.4))
                            .map(|f| (f.cell, uses_vlm.then(|| agent.values.value_around(f.x, f.y))))
                            .collect();
                        let cell_m = agent.map.geo.cell_m;
                        let candidates: Vec<_> = frontiers
                            .into_iter()
                            .filter_map(|(cell, value)| {
                                agent.planner.cost_m(cell as usize, cell_m).map(|cost| frontier::Candidate { cell, value, cost })
                            })
                            .collect();
                        let reference = frontier::rank(&candidates, agent.cfg.value_tie).map(|i| candidates[i].cell);
                        assert_eq!(lazy, reference, "{} ({policy}) at step {}", spec.id, rec.step);
                        compared += 1;
                    }
                    if rec.action == Action::Stop {
                        break;
                    }
                    obs = env.step(rec.action).unwrap();
                }
            }
        }
        assert!(compared > 100, "only {compared} choices compared");
    }
}
