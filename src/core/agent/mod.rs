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
//! Policies: `full` (the paper: history in the prompt and the paper's oscillation
//! fallback), `no-history` (both removed: the paper's ablation), `fbe` (frontier-based
//! exploration: nearest frontier, no VLM, detections approached without verification).
//! Each mechanism is also a switch of its own ([`Mechanisms`]): the history in the prompt,
//! the paper's fallback, and the flip-flop commitment (ours, off in every preset).
//!
//! Files by the paper's stages: `config` (policies and parameters), `step_record` (the
//! step record and the hash link), `state` (what the stages keep between steps), `explore` (direction scores → value map, frontier
//! choice, the history fallback and the flip-flop commitment), `goal` (detection,
//! verification, segmentation, the approach), `learned` (navigation by the geometric
//! navigator or the learned PointNav oracle). [`Agent::step`] calls them in order, and
//! announces each to a stage probe a bench may install (`stages`: where a step's time
//! goes, with nothing reaching the step).

mod config;
mod explore;
mod goal;
mod learned;
#[cfg(test)]
mod mechanisms;
pub mod stages;
mod state;
mod step_record;

pub use config::{AgentConfig, Mechanisms, OnVlmError, Policy};
pub use stages::{observe_stages, Stage};
pub use step_record::{FallbackEvent, Phase, StepRecord, VlmExchange};

use crate::core::frontier::Frontiers;
use crate::core::grid::ChangeLog;
use crate::core::history::{ActionHistory, FlipFlop};
use crate::core::navigator::GeometricNavigator;
use crate::core::obstacle_map::ObstacleMap;
use crate::core::planner::Planner;
use crate::core::prompt::Prompts;
use crate::core::value_map::ValueMap;
use crate::math::{cos, sin, Pose2};
use crate::oracle::detector::Detection;
use crate::oracle::env::{CameraSpec, Observation};
use crate::oracle::frame::Frame;
use crate::oracle::vlm::{VlmError, VlmReply};
use crate::oracle::{OracleError, Oracles};
use crate::task::{Action, Category};
use state::{ApproachState, LearnedNavState};
use std::sync::Arc;
use step_record::{HashLink, StepDigest};

#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error("step {step}: {source}")]
    Oracle { step: u32, source: OracleError },
    #[error("the agent was stepped after it stopped")]
    Finished,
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
    /// `vlfm`: the frontier point pursued last and its value then (VLFM's `_last_frontier`,
    /// `_last_value`), for VLFM's rule of sticking to it.
    vlfm_last: Option<((f64, f64), f32)>,
    /// `vlfm`: VLFM's object point cloud, its goal point this step, and the navigable
    /// cells near that point (squared distance in µm², cell), nearest first.
    cloud: crate::core::object_cloud::ObjectCloud,
    vlfm_goal: Option<(f64, f64)>,
    vlfm_near: Vec<(u64, u32)>,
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
    /// Scratch buffers kept between steps (the plan's targets, the ranked candidates), so
    /// the per-step decision allocates no map-sized work.
    targets: Vec<u32>,
    candidates: Vec<(std::cmp::Reverse<i64>, u32)>,
    log: ChangeLog,
    link: HashLink,
    step: u32,
    /// The object points of the current approach, kept for pictures.
    pub object_points: Vec<(f64, f64)>,
}

/// An agent's four maps, cleared: what [`Agent::with_maps`] starts a later agent from.
pub struct SpareMaps {
    map: ObstacleMap,
    frontiers: Frontiers,
    values: ValueMap,
    planner: Planner,
}

impl SpareMaps {
    fn new(geo: crate::core::grid::MapGeometry, cfg: &AgentConfig) -> SpareMaps {
        SpareMaps {
            map: ObstacleMap::new(geo, cfg.obstacle),
            frontiers: Frontiers::new(geo, cfg.frontier),
            values: ValueMap::new(geo, cfg.value_map),
            planner: Planner::new(geo.cells()),
        }
    }
}

/// What stage 6 decided: the action, and what the record says about why.
struct Decision {
    action: Action,
    goal: Option<[f64; 2]>,
    frontier: Option<u32>,
    fallback: Option<FallbackEvent>,
}

impl Agent {
    pub fn new(cfg: AgentConfig, target: Category, cam: CameraSpec, prompts: Arc<Prompts>) -> Agent {
        Agent::with_maps(cfg, target, cam, prompts, None)
    }

    /// [`Agent::new`], on the maps a finished agent left ([`Agent::into_maps`]) when they
    /// have this configuration's geometry and obstacle rules: the same agent, bit for
    /// bit (every layer is as a new map's), without allocating and zeroing 15 MB of map
    /// layers, which costs more than a short episode's steps (docs/performance.md).
    pub fn with_maps(cfg: AgentConfig, target: Category, cam: CameraSpec, prompts: Arc<Prompts>, spare: Option<SpareMaps>) -> Agent {
        let geo = cfg.map;
        let link = HashLink::start(&(&cfg, target, cam));
        let SpareMaps { map, mut frontiers, mut values, planner } = match spare {
            Some(s) if s.map.geo == geo && s.map.cfg == cfg.obstacle => s,
            _ => SpareMaps::new(geo, &cfg),
        };
        // Configurations the layers do not depend on.
        frontiers.cfg = cfg.frontier;
        values.cfg = cfg.value_map;
        Agent {
            map,
            frontiers,
            values,
            planner,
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
            vlfm_last: None,
            cloud: Default::default(),
            vlfm_goal: None,
            vlfm_near: Vec::new(),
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
            log: ChangeLog::default(),
            link,
            step: 0,
            object_points: Vec::new(),
        }
    }

    /// The agent's maps, cleared back to new ones (only where the episode wrote), for
    /// [`Agent::with_maps`].
    pub fn into_maps(self) -> SpareMaps {
        let Agent { mut map, mut frontiers, mut values, mut planner, .. } = self;
        frontiers.clear(map.geo);
        map.clear();
        values.clear();
        planner.clear();
        SpareMaps { map, frontiers, values, planner }
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }
    pub fn hash_hex(&self) -> String {
        self.link.hex()
    }
    pub fn pose(&self) -> Pose2 {
        self.pose
    }

    /// One decision, as a sequence of the paper's stages. Oracle failures surface as
    /// errors; nothing is half-applied to the hash chain.
    pub fn step(&mut self, obs: &Observation, oracles: &mut Oracles<'_>) -> Result<StepRecord, AgentError> {
        if self.phase == Phase::Done {
            return Err(AgentError::Finished);
        }
        let step = self.step;
        let oerr = |source: OracleError| AgentError::Oracle { step, source };
        self.pose = obs.odometry;
        let frame = &obs.frame;
        // Each stage announced to a stage probe, if a bench installed one (`stages`:
        // nothing it does reaches the step).
        let _end = stages::StepEnd;
        // 1. What the last action did.
        stages::enter(Some(Stage::LastAction));
        let collided = self.observe_last_action();
        // 2. Maps (§II-A): obstacles, frontiers.
        stages::enter(Some(Stage::Maps));
        self.update_maps(frame);
        // 3. VLM direction scores → value map (§II-B, Eq. 1–3).
        stages::enter(Some(Stage::Directions));
        let mut vlm_log = Vec::new();
        self.score_directions(frame, oracles, step, &mut vlm_log)?;
        // 4. Detection → verification → segmentation → waypoints (§II-D).
        stages::enter(Some(Stage::Detections));
        let detection = self.check_detections(frame, oracles, step, &mut vlm_log)?;
        // 5. One plan from here for everything below.
        stages::enter(Some(Stage::Plan));
        self.plan();
        // 6. Act by phase: explore (with the history fallback, §II-C) or approach.
        stages::enter(Some(Stage::Act));
        let decision = self.act(step, frame, &mut oracles.pointnav).map_err(oerr)?;
        // 7. Record and hash.
        stages::enter(Some(Stage::Record));
        Ok(self.finish_step(step, collided, detection, vlm_log, decision))
    }

    /// Stage 1: whether the last action collided; a forward move that did not move marks
    /// what is just ahead as blocked. Pushes the last action into the history.
    fn observe_last_action(&mut self) -> bool {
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
        collided
    }

    /// Stage 2: the obstacle map from this frame's depth, then the frontiers it changed.
    fn update_maps(&mut self, frame: &Arc<Frame>) {
        self.map.update(frame, &self.cam, &self.pose, &mut self.log);
        let dirty = self.map.dirty.unwrap_or_else(|| self.map.geo.rect_around(self.pose.x, self.pose.y, 1.0));
        self.frontiers.update(&self.map, dirty);
    }

    /// Stage 5: plan from here, once, for everything below: to every frontier while
    /// exploring, to the waypoints while approaching (the search stops when all of them
    /// are settled). The initial turn needs no plan.
    fn plan(&mut self) {
        let init_turning = self.phase == Phase::Initialization && self.init_left > 0;
        if let (false, Some(s)) = (init_turning, self.map.geo.cell(self.pose.x, self.pose.y)) {
            let mut targets = std::mem::take(&mut self.targets);
            targets.clear();
            targets.extend(self.frontiers.list.iter().map(|f| f.cell));
            if let Some(st) = &self.approach {
                targets.extend(st.waypoints.iter().filter_map(|&(x, y)| self.map.geo.cell(x, y)).map(|c| c as u32));
            }
            targets.extend(self.vlfm_near.iter().map(|&(_, c)| c));
            self.planner.plan(&self.map, s, self.cfg.navigator.margin_cells, &targets);
            self.targets = targets;
        }
    }

    /// Stage 6: the action by phase — the initial turn, exploration, or the approach
    /// (which gives up into exploration).
    fn act(
        &mut self,
        step: u32,
        frame: &Arc<Frame>,
        pn: &mut Option<&mut dyn crate::oracle::pointnav::PointNavPolicy>,
    ) -> Result<Decision, OracleError> {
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
        let action = match self.phase {
            Phase::Initialization => Action::TurnLeft,
            Phase::GoalNavigation => match self.approach_action(frame, pn, &mut goal)? {
                Some(a) => a,
                None => {
                    self.enter_exploration();
                    self.explore_action(step, frame, pn, &mut goal, &mut frontier, &mut fallback)?
                }
            },
            Phase::Exploration => self.explore_action(step, frame, pn, &mut goal, &mut frontier, &mut fallback)?,
            Phase::Done => Action::Stop,
        };
        if action == Action::Stop {
            self.phase = Phase::Done;
        }
        Ok(Decision { action, goal, frontier, fallback })
    }

    /// Stage 7: the step's record, linked into the hash chain with the maps' changes.
    fn finish_step(
        &mut self,
        step: u32,
        collided: bool,
        detection: Option<Detection>,
        vlm_log: Vec<VlmExchange>,
        d: Decision,
    ) -> StepRecord {
        let Decision { action, goal, frontier, fallback } = d;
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
        self.link.link(&digest, &self.log.bytes);
        self.log.clear();
        self.last = Some((action, self.pose));
        self.step += 1;
        tracing::debug!(target: "histnav::agent", step, ?action, phase = ?record_phase, ?frontier, ?goal, fallback = fallback.is_some(), "step");
        StepRecord {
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
        }
    }

    /// A VLM result under the error policy: Ok(Ok(reply)), Ok(Err(error)) when the
    /// failure is skipped, Err when it stops the episode. A replay divergence and a stop
    /// (SIGINT, SIGTERM) always stop it.
    fn vlm_answer(&self, r: Result<VlmReply, VlmError>, step: u32) -> Result<Result<VlmReply, VlmError>, AgentError> {
        match r {
            Ok(reply) => Ok(Ok(reply)),
            // A stop is never skipped: the episode must end without a result.
            Err(e @ (VlmError::Divergence(_) | VlmError::Stopped { .. })) => Err(AgentError::Oracle { step, source: e.into() }),
            Err(e) if self.cfg.on_vlm_error == OnVlmError::Skip => {
                tracing::warn!(target: "histnav::agent", step, "VLM failed, step continues without it: {e}");
                Ok(Err(e))
            }
            Err(e) => Err(AgentError::Oracle { step, source: e.into() }),
        }
    }

    fn enter_exploration(&mut self) {
        self.phase = Phase::Exploration;
        self.explore_from = self.history.records.len();
        self.approach = None;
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
}

pub(super) fn dist2(a: (f64, f64), b: (f64, f64)) -> f64 {
    (a.0 - b.0) * (a.0 - b.0) + (a.1 - b.1) * (a.1 - b.1)
}

pub(super) fn centroid(p: &[(f64, f64)]) -> Option<(f64, f64)> {
    if p.is_empty() {
        return None;
    }
    let n = p.len() as f64;
    Some((p.iter().map(|q| q.0).sum::<f64>() / n, p.iter().map(|q| q.1).sum::<f64>() / n))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::frontier;
    use crate::eval::config::RunConfig;
    use crate::eval::episodes::generate;
    use crate::oracle::env::Env;
    use crate::run::builtin_world::builtin_env;
    use crate::run::oracle_set::OracleSet;

    /// Runs `spec` on `agent` (at most `steps` steps) and returns every step's hash.
    fn hashes(cfg: &RunConfig, spec: &crate::eval::episodes::EpisodeSpec, agent: &mut Agent, steps: usize) -> Vec<String> {
        let (mut env, _) = builtin_env(cfg, spec);
        let mut o = OracleSet::new(cfg, &spec.id).unwrap();
        let mut oracles = o.borrow(cfg);
        let mut obs = env.reset().unwrap();
        let mut out = Vec::new();
        for _ in 0..steps {
            let rec = agent.step(&obs, &mut oracles).unwrap();
            out.push(rec.hash.clone());
            if rec.action == Action::Stop {
                break;
            }
            obs = env.step(rec.action).unwrap();
        }
        out
    }

    #[test]
    fn a_cleared_map_is_a_new_one() {
        // After real episodes of every policy, each of the four maps, cleared where the
        // episode wrote, equals a new map in every cell and field; and the next episode run
        // on them makes every decision a new agent makes (the same hash, step after step).
        let prompts = Arc::new(Prompts::default());
        for policy in [Policy::Full, Policy::NoHistory, Policy::Fbe, Policy::Vlfm] {
            let mut cfg = RunConfig::new(policy, CameraSpec::with_resolution(64, 48), &prompts, 0);
            cfg.agent.map.size = 300;
            let specs = generate(3, 11).episodes;
            let mut spare = None;
            for spec in &specs {
                let mut agent = Agent::with_maps(cfg.agent.clone(), spec.target, cfg.camera, prompts.clone(), spare.take());
                let reused = hashes(&cfg, spec, &mut agent, 120);
                let mut fresh = Agent::new(cfg.agent.clone(), spec.target, cfg.camera, prompts.clone());
                assert_eq!(reused, hashes(&cfg, spec, &mut fresh, 120), "{policy} {}: the hashes differ", spec.id);
                assert!(
                    agent.map.obstacle_cells > 0 && agent.frontiers.frontier_cells().next().is_some(),
                    "{policy} {}: a map to clear",
                    spec.id
                );
                let maps = agent.into_maps();
                let new = SpareMaps::new(cfg.agent.map, &cfg.agent);
                let differs = [
                    maps.map.differs_from(&new.map),
                    maps.frontiers.differs_from(&new.frontiers),
                    maps.values.differs_from(&new.values),
                    maps.planner.differs_from(&new.planner),
                ];
                assert_eq!(differs, [None; 4], "{policy} {}: cleared maps differ from new ones", spec.id);
                spare = Some(maps);
            }
        }
    }

    #[test]
    fn a_probe_sees_every_stage_in_order_and_changes_nothing() {
        // Episodes of every policy with a stage probe installed: each step announces the
        // seven stages in order and then its return, and makes the decisions it makes
        // without a probe (the same hash, step after step).
        let prompts = Arc::new(Prompts::default());
        for policy in [Policy::Full, Policy::Fbe, Policy::Vlfm] {
            let mut cfg = RunConfig::new(policy, CameraSpec::with_resolution(64, 48), &prompts, 0);
            cfg.agent.map.size = 300;
            let spec = &generate(1, 11).episodes[0];
            let seen = std::rc::Rc::new(std::cell::RefCell::new(Vec::new()));
            let into = seen.clone();
            let probed = observe_stages(Box::new(move |s| into.borrow_mut().push(s)), || {
                let mut agent = Agent::new(cfg.agent.clone(), spec.target, cfg.camera, prompts.clone());
                hashes(&cfg, spec, &mut agent, 60)
            });
            let mut agent = Agent::new(cfg.agent.clone(), spec.target, cfg.camera, prompts.clone());
            assert_eq!(probed, hashes(&cfg, spec, &mut agent, 60), "{policy}: the probe changed a decision");
            let step: Vec<Option<Stage>> = Stage::ALL.iter().copied().map(Some).chain([None]).collect();
            let seen = seen.borrow();
            assert_eq!(seen.len(), step.len() * probed.len(), "{policy}: eight calls per step");
            for (k, calls) in seen.chunks(step.len()).enumerate() {
                assert_eq!(calls, &step[..], "{policy}, step {k}");
            }
        }
        // Outside `observe_stages` no probe is left behind.
        let left = std::rc::Rc::new(std::cell::Cell::new(0));
        let count = left.clone();
        observe_stages(Box::new(move |_| count.set(count.get() + 1)), || ());
        let cfg = RunConfig::new(Policy::Fbe, CameraSpec::with_resolution(64, 48), &prompts, 0);
        let spec = &generate(1, 11).episodes[0];
        let mut agent = Agent::new(cfg.agent.clone(), spec.target, cfg.camera, prompts.clone());
        hashes(&cfg, spec, &mut agent, 3);
        assert_eq!(left.get(), 0, "a probe outlived observe_stages");
    }

    #[test]
    fn maps_of_another_geometry_or_obstacle_rule_are_not_reused() {
        let prompts = Arc::new(Prompts::default());
        let mut cfg = RunConfig::new(Policy::Full, CameraSpec::with_resolution(64, 48), &prompts, 0);
        cfg.agent.map.size = 300;
        let spec = &generate(1, 11).episodes[0];
        let spare = || Agent::new(cfg.agent.clone(), spec.target, cfg.camera, prompts.clone()).into_maps();
        let mut other = cfg.agent.clone();
        other.map.size = 200;
        let agent = Agent::with_maps(other.clone(), spec.target, cfg.camera, prompts.clone(), Some(spare()));
        assert_eq!(agent.map.geo.size, 200);
        let mut other = cfg.agent.clone();
        other.obstacle.agent_radius = 0.3;
        let agent = Agent::with_maps(other.clone(), spec.target, cfg.camera, prompts.clone(), Some(spare()));
        assert_eq!(agent.map.cfg.agent_radius, 0.3);
        assert_eq!(agent.map.differs_from(&ObstacleMap::new(other.map, other.obstacle)), None);
    }

    /// The lazy frontier choice (a value bucket at a time, [`Planner::nearest`] in it) is
    /// the reference order's [`frontier::rank`] over every reachable frontier with its
    /// finished-search cost, step after step of real episodes.
    #[test]
    fn vlfm_keeps_its_last_frontier_while_its_value_holds_as_vlfms_code_does() {
        // Each choice is the ranking's, except where VLFM's rule keeps the last frontier:
        // one within 0.5 m of it whose value now is above its value then less 0.01.
        let prompts = Arc::new(Prompts::default());
        let mut cfg = RunConfig::new(Policy::Vlfm, CameraSpec::with_resolution(96, 72), &prompts, 0);
        cfg.agent.map.size = 400;
        let (mut kept, mut compared) = (0, 0);
        for spec in generate(4, 7).episodes {
            let (mut env, _) = builtin_env(&cfg, &spec);
            let mut o = OracleSet::new(&cfg, &spec.id).unwrap();
            let mut oracles = o.borrow(&cfg);
            let mut agent = Agent::new(cfg.agent.clone(), spec.target, cfg.camera, prompts.clone());
            let mut obs = env.reset().unwrap();
            for _ in 0..150 {
                let rec = agent.step(&obs, &mut oracles).unwrap();
                if agent.phase == Phase::Exploration && agent.planner.region.is_some() {
                    let last = agent.vlfm_last;
                    agent.vlfm_last = None;
                    let ranked = agent.choose_frontier();
                    agent.vlfm_last = last;
                    let chosen = agent.choose_frontier();
                    compared += 1;
                    // The ranking's choice is the highest-valued reachable frontier (VLFM's
                    // `sorted_pts[0]`: no tie band).
                    let cell_m = agent.map.geo.cell_m;
                    let value = |f: &crate::core::frontier::Frontier| {
                        agent.values.vlfm_waypoint_value(f.x, f.y, crate::core::value_map::VLFM_WAYPOINT_RADIUS_M)
                    };
                    let open: Vec<_> = agent.open_frontiers().cloned().collect();
                    let best = open
                        .iter()
                        .filter(|f| agent.planner.cost_m(f.cell as usize, cell_m).is_some())
                        .map(value)
                        .fold(f32::NEG_INFINITY, f32::max);
                    if let Some((cell, _)) = ranked {
                        let f = agent.frontiers.list.iter().find(|f| f.cell == cell).unwrap();
                        assert!(value(f) >= best - 1e-6, "{} step {}: {} chosen, {best} there", spec.id, rec.step, value(f));
                    }
                    if chosen != ranked {
                        let ((lx, ly), then) = last.expect("only the last frontier overrides the ranking");
                        let (_, (x, y)) = chosen.expect("a kept frontier");
                        assert!(dist2((x, y), (lx, ly)) <= 0.25, "{} step {}: kept a frontier away from the last", spec.id, rec.step);
                        let now = agent.values.vlfm_waypoint_value(x, y, crate::core::value_map::VLFM_WAYPOINT_RADIUS_M);
                        assert!(now + 0.01 > then, "{} step {}: kept a frontier whose value fell", spec.id, rec.step);
                        kept += 1;
                    }
                }
                if rec.action == Action::Stop {
                    break;
                }
                obs = env.step(rec.action).unwrap();
            }
        }
        assert!(compared > 50 && kept > 0, "{kept} kept of {compared} compared");
    }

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
                        let frontiers: Vec<_> =
                            agent.open_frontiers().map(|f| (f.cell, uses_vlm.then(|| agent.values.value_around(f.x, f.y)))).collect();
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
