//! One episode: the loop that connects an environment, the oracles (behind the
//! episode's memo) and the agent, and counts what the result reports.

use crate::core::agent::{Agent, StepRecord};
use crate::core::prompt::Prompts;
use crate::eval::config::RunConfig;
use crate::eval::episodes::EpisodeSpec;
use crate::eval::failure::FailureCause;
use crate::eval::metrics::EpisodeMetrics;
use crate::eval::results::{EpisodeResult, ParseCounts};
use crate::math::Pose2;
use crate::oracle::env::Env;
use crate::oracle::layer::LayeredOracles;
use crate::oracle::memo::Memo;
use crate::oracle::vlm::parse::ParseStatus;
use crate::oracle::Oracles;
use crate::run::error::RunError;
use crate::sim::Scene;
use crate::task::Action;
use std::sync::Arc;

/// What an episode leaves behind besides its result: for pictures.
pub struct Artifacts {
    pub true_path: Vec<Pose2>,
    pub agent: Agent,
    /// The house, when the world has one to draw (the builtin world).
    pub scene: Option<Arc<Scene>>,
    pub start: Pose2,
    /// The last step's record: the chosen frontier and waypoint it drew.
    pub last: Option<StepRecord>,
    /// Whether `true_path` is the odometry composed with the start (a picture from a
    /// trace) rather than the environment's true poses.
    pub path_is_odometry: bool,
    /// The env's own top-down map (an exec env that sends one), drawn under the agent's
    /// map when there is no house.
    pub top_down: Option<Arc<crate::oracle::env::TopDown>>,
}

/// What an observer of a step sees besides its record: for pictures and exports.
pub struct StepView<'a> {
    /// The environment's true pose before the step's action (a replay does not know it:
    /// the origin).
    pub true_pose: Pose2,
    /// The agent after the step: its maps, frontiers, value map and pose estimate.
    pub agent: &'a Agent,
    /// The observation the step decided on.
    pub observation: &'a crate::oracle::env::Observation,
}

/// Runs one episode through any environment and oracles; `on_step` sees every record.
pub fn drive(
    cfg: &RunConfig,
    prompts: &Arc<Prompts>,
    spec: &EpisodeSpec,
    env: &mut dyn Env,
    oracles: Oracles<'_>,
    mut on_step: impl FnMut(&StepRecord, Pose2) -> Result<(), RunError>,
) -> Result<(EpisodeResult, Agent), RunError> {
    drive_observed(cfg, prompts, spec, env, oracles, |rec, view| on_step(rec, view.true_pose))
}

/// [`drive`], with every step's record shown to `on_step` together with the agent and
/// the observation (read only: nothing an observer does reaches the episode).
pub fn drive_observed(
    cfg: &RunConfig,
    prompts: &Arc<Prompts>,
    spec: &EpisodeSpec,
    env: &mut dyn Env,
    oracles: Oracles<'_>,
    mut on_step: impl FnMut(&StepRecord, &StepView<'_>) -> Result<(), RunError>,
) -> Result<(EpisodeResult, Agent), RunError> {
    let id = spec.id.clone();
    // A request answered once in the episode is answered again from the memo, live or not.
    let memo = Memo::default();
    let mut memo_oracles = LayeredOracles::new(&memo, oracles);
    let mut agent = crate::run::map_pool::agent(cfg.agent.clone(), spec.target, env.camera(), prompts.clone());
    let mut obs = env.reset().map_err(|source| RunError::Env { id: id.clone(), source })?;
    let (mut queries, mut parse, mut rejected, mut fallbacks, mut collisions) = (0u32, ParseCounts::default(), 0u32, 0u32, 0u32);
    let (mut vlm_errors, mut oscillating) = (0u32, 0u32);
    // Set at the last step: whether its stop came while exploring.
    let mut stopped_exploring;
    let mut phase_before = crate::core::agent::Phase::Initialization;
    // What the world showed in the box of the last detection the agent pursued (put in
    // words once, at the end, if a wrong stop needs it).
    let mut pursued: Option<Result<Option<(crate::sim::category::ObjectClass, u16)>, ()>> = None;
    loop {
        let rec = agent.step(&obs, &mut memo_oracles.oracles()).map_err(|source| RunError::Agent { id: id.clone(), source })?;
        for x in &rec.vlm {
            queries += 1;
            match x.status {
                Some(ParseStatus::Ok) => parse.ok += 1,
                Some(ParseStatus::Partial) => parse.partial += 1,
                Some(ParseStatus::Unparseable) => parse.unparseable += 1,
                None => {
                    if x.answer == Some(false) {
                        rejected += 1;
                    }
                }
            }
        }
        fallbacks += rec.fallback.is_some() as u32;
        collisions += rec.collided as u32;
        vlm_errors += rec.vlm.iter().filter(|x| x.error.is_some()).count() as u32;
        // The executed history up to this step, by the paper's oscillation rules (§II-C):
        // counted for every policy, whether or not it has the fallback.
        oscillating += crate::core::history::oscillating(agent.history.last(crate::core::history::PROGRESS_WINDOW)) as u32;
        if let Some(d) = &rec.detection {
            let f = &obs.frame;
            // Err: the frame has no semantics to tell.
            pursued = Some(f.semantic.as_ref().map(|sem| crate::sim::category::object_in_box(sem, f.width, f.height, d.bbox)).ok_or(()));
        }
        on_step(&rec, &StepView { true_pose: env.true_pose(), agent: &agent, observation: &obs })?;
        // A stop that exploration made (no frontier left to go to, explore.rs), not an
        // approach's end: the step began exploring (the record's phase is the one after the
        // decision, Done for any stop; the previous step's is where this one began) and
        // saw no detection that could have started an approach within it.
        use crate::core::agent::Phase;
        stopped_exploring =
            rec.action == Action::Stop && rec.detection.is_none() && matches!(phase_before, Phase::Initialization | Phase::Exploration);
        phase_before = rec.phase;
        // This observation is spent: let its frame go before asking for the next, so an
        // env that draws into a frame nobody holds (the builtin one) can reuse it instead
        // of allocating one per step.
        drop(obs);
        obs = env.step(rec.action).map_err(|source| RunError::Env { id: id.clone(), source })?;
        if rec.action == Action::Stop || obs.step >= cfg.max_steps || env.done() {
            break;
        }
    }
    let [v, d, s, p] = memo.hits();
    tracing::debug!(episode = %id, vlm = v, detector = d, segmenter = s, pointnav = p, "requests answered from the episode's memo (no call)");
    let measures = env.measures();
    if let Some(why) = measures.problem() {
        return Err(RunError::Env { id, source: crate::oracle::env::EnvError::Failed(format!("the episode's measures: {why}")) });
    }
    let m = EpisodeMetrics::from_measures(&measures);
    let mut result = EpisodeResult {
        id,
        scene_seed: spec.scene_seed,
        target: spec.target,
        policy: cfg.agent.policy,
        success: m.success,
        spl: m.spl,
        soft_spl: m.soft_spl,
        steps: m.steps,
        path_length: m.path_length,
        distance_to_goal: m.distance_to_goal,
        geodesic_distance: m.geodesic_distance,
        called_stop: m.called_stop,
        vlm_queries: queries,
        vlm_parse: parse,
        verifications_rejected: rejected,
        fallbacks,
        collisions,
        vlm_errors,
        env_metrics: env.env_metrics(),
        env_error: None,
        oscillating_steps: oscillating,
        saw_target: measures.target_first_seen.map(|s| s.is_some()),
        failure_cause: None,
        taken_for: None,
        exploration_exhausted: stopped_exploring,
        final_hash: agent.hash_hex(),
    }
    .with_failure_cause();
    if let Some(FailureCause::FalsePositiveStop | FailureCause::StoppedNearTarget) = result.failure_cause {
        result.taken_for = pursued.map(|p| match p {
            Ok(Some((class, instance))) => format!("{} #{instance}", class.as_str()),
            Ok(None) => "no object (the box shows no object's pixels)".into(),
            Err(()) => "unknown (the environment sends no semantics)".into(),
        });
        // A wrong stop whose box showed the target is an approach that stopped short.
        result = result.with_failure_cause();
    }
    Ok((result, agent))
}

/// One episode through any environment and oracles, with the agent's true path (the
/// start, the pose before every step, the last pose) for pictures.
pub fn run_episode(
    cfg: &RunConfig,
    prompts: &Arc<Prompts>,
    spec: &EpisodeSpec,
    env: &mut dyn Env,
    oracles: Oracles<'_>,
) -> Result<(EpisodeResult, Agent, Vec<Pose2>, Option<StepRecord>), RunError> {
    // The true pose before every step (the first: where reset put the agent, in the env's
    // frame — the world's for the builtin houses, the start-relative one for an exec env),
    // then the last pose.
    let mut path = Vec::new();
    let mut last = None;
    let (result, agent) = drive(cfg, prompts, spec, env, oracles, |rec, p| {
        path.push(p);
        last = Some(rec.clone());
        Ok(())
    })?;
    path.push(env.true_pose());
    Ok((result, agent, path, last))
}
