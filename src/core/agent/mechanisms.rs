#![cfg(test)]
//! Each of the agent's mechanisms specified by a test of its own, on real builtin episodes
//! stepped one at a time (the agent's private state is visible here): the paper's
//! oscillation fallback, the flip-flop commitment, no fallback without history, a
//! rejected object not asked about again, an unsure one asked again when due.

use super::goal::{SAME_OBJECT_M, UNSURE_RETRY_STEPS};
use super::*;
use crate::core::approach;
use crate::core::history;
use crate::eval::config::RunConfig;
use crate::eval::episodes::generate;
use crate::oracle::vlm::parse::parse_verify;
use crate::oracle::vlm::Vlm;
use crate::run::builtin_world::builtin_env;
use crate::run::oracle_set::OracleSet;
use crate::sim::oracles::{SimVlmConfig, SimulatedVlm};

/// The simulated VLM, except that every verification gets `verify_reply`.
struct FixedVerdict {
    inner: SimulatedVlm,
    verify_reply: &'static str,
}

impl Vlm for FixedVerdict {
    fn model(&self) -> &str {
        self.inner.model()
    }
    fn is_simulated(&self) -> bool {
        true
    }
    fn query(&mut self, req: &crate::oracle::vlm::VlmRequest) -> Result<VlmReply, VlmError> {
        // A verification is the request asking yes or no (it says so in its text).
        if req.prompt.to_ascii_lowercase().contains("yes or no") {
            Ok(VlmReply { text: self.verify_reply.into() })
        } else {
            self.inner.query(req)
        }
    }
}

/// Steps `episodes` builtin episodes of `policy` at 96×72 (the VLM's verdicts fixed when
/// `verify_reply` is given), calling `each(agent before, agent after, observation, record)`.
fn episodes(
    policy: Policy,
    n: usize,
    seed: u64,
    verify_reply: Option<&'static str>,
    each: impl FnMut(&mut Agent, &Observation, &StepRecord),
) {
    episodes_with(policy, None, n, seed, verify_reply, each)
}

/// [`episodes`] with the component switches set to `mechanisms` (the preset's when None).
fn episodes_with(
    policy: Policy,
    mechanisms: Option<Mechanisms>,
    episodes: usize,
    seed: u64,
    verify_reply: Option<&'static str>,
    mut each: impl FnMut(&mut Agent, &Observation, &StepRecord),
) {
    let prompts = Arc::new(Prompts::default());
    let mut cfg = RunConfig::new(policy, CameraSpec::with_resolution(96, 72), &prompts, 0);
    cfg.agent.map.size = 400;
    cfg.max_steps = 250;
    if mechanisms.is_some() {
        cfg.agent.mechanisms = mechanisms;
    }
    for spec in generate(episodes, seed).episodes {
        let (mut env, _) = builtin_env(&cfg, &spec);
        let mut o = OracleSet::new(&cfg, &spec.id).unwrap();
        let mut fixed = verify_reply.map(|r| FixedVerdict { inner: SimulatedVlm::new(SimVlmConfig::default()), verify_reply: r });
        let mut oracles = o.borrow(&cfg);
        if let Some(f) = fixed.as_mut() {
            oracles.vlm = Some(f);
        }
        let mut agent = Agent::new(cfg.agent.clone(), spec.target, cfg.camera, prompts.clone());
        let mut obs = crate::oracle::env::Env::reset(&mut env).unwrap();
        for _ in 0..cfg.max_steps {
            let rec = agent.step(&obs, &mut oracles).unwrap();
            each(&mut agent, &obs, &rec);
            if rec.action == Action::Stop {
                break;
            }
            obs = crate::oracle::env::Env::step(&mut env, rec.action).unwrap();
        }
    }
}

#[test]
fn on_oscillation_the_agent_moves_forward_instead_of_the_turn() {
    let mut fired = 0;
    episodes(Policy::Full, 10, 2024, None, |agent, _, rec| {
        if let Some(f) = &rec.fallback {
            fired += 1;
            // The fallback action is executed, in place of the turn the navigator chose.
            assert_eq!(rec.action, Action::MoveForward, "step {}: {f:?}", rec.step);
            assert!(f.replaced.is_turn(), "step {}: replaced {:?}", rec.step, f.replaced);
            if f.rule == "action_history" {
                // And the history it read did oscillate (the agent's own, since exploring).
                let h = &agent.history.records[agent.explore_from.min(agent.history.records.len())..];
                assert!(history::check(h).oscillating, "step {}: {:?}", rec.step, history::check(h));
            }
        }
    });
    assert!(fired > 0, "no fallback fired on these episodes: the test checks nothing");
}

#[test]
fn the_flip_flop_commitment_holds_its_frontier_for_the_stated_steps() {
    let (mut windows, mut held) = (0, 0);
    let mut before: Option<(u32, Option<u32>)> = None; // (commit_until, current) before the step
    let flip_flop = Mechanisms { flip_flop: true, ..Policy::Full.mechanisms() };
    episodes_with(Policy::Full, Some(flip_flop), 10, 2024, None, |agent, _, rec| {
        if rec.step == 0 {
            before = None;
        }
        if rec.fallback.as_ref().is_some_and(|f| f.rule == "frontier_flip_flop") {
            windows += 1;
            // The window is the stated number of steps from the flip-flop on.
            assert_eq!(agent.commit_until, rec.step + agent.cfg.flip_flop_commit_steps, "step {}", rec.step);
        }
        if let Some((until, Some(current))) = before {
            let still_there = agent.frontiers.list.iter().any(|f| f.cell == current)
                && agent.planner.cost_m(current as usize, agent.map.geo.cell_m).is_some();
            if rec.step < until && agent.phase == Phase::Exploration && rec.frontier.is_some() && still_there {
                assert_eq!(rec.frontier, Some(current), "step {}: the committed frontier was left", rec.step);
                held += 1;
            }
        }
        before = Some((agent.commit_until, agent.current));
    });
    assert!(windows > 0 && held > 0, "{windows} commitment windows, {held} steps held: the test checks nothing");
}

#[test]
fn each_switch_turns_its_own_mechanism_off() {
    let full = Policy::Full.mechanisms();
    let rules = |m: Mechanisms| {
        let mut seen = std::collections::BTreeSet::new();
        episodes_with(Policy::Full, Some(m), 10, 2024, None, |_, _, rec| {
            if let Some(f) = &rec.fallback {
                seen.insert(f.rule.clone());
            }
        });
        seen
    };
    // The preset `full` is the paper: its fallback fires, the flip-flop rule (ours) never.
    let preset = rules(full);
    assert!(preset.contains("action_history") && !preset.contains("frontier_flip_flop"), "{preset:?}");
    let both = rules(Mechanisms { flip_flop: true, ..full });
    assert!(both.contains("frontier_flip_flop"), "{both:?}");
    assert!(rules(Mechanisms { paper_fallback: false, ..full }).is_empty());
    let only_flip = rules(Mechanisms { paper_fallback: false, flip_flop: true, ..full });
    assert!(!only_flip.contains("action_history") && only_flip.contains("frontier_flip_flop"), "{only_flip:?}");
}

#[test]
fn a_policy_without_history_never_falls_back() {
    for policy in [Policy::NoHistory, Policy::Fbe] {
        episodes(policy, 10, 2024, None, |_, _, rec| {
            assert!(rec.fallback.is_none(), "{policy} step {}: {:?}", rec.step, rec.fallback);
        });
    }
}

/// The rough centroid of a step's detection, as the agent computes it.
fn centroid_of(agent: &Agent, obs: &Observation, det: &Detection) -> Option<(f64, f64)> {
    let f = &obs.frame;
    let rough = approach::backproject(f, &agent.cam, &agent.pose(), &approach::box_mask(f.width, f.height, det.bbox), 200);
    centroid(&rough)
}

#[test]
fn after_a_no_the_same_object_is_not_asked_about_again() {
    let (mut rejected, mut asked): (Vec<(f64, f64)>, u32) = (Vec::new(), 0);
    episodes(Policy::Full, 6, 7, Some("No."), |agent, obs, rec| {
        if rec.step == 0 {
            rejected.clear();
        }
        for x in rec.vlm.iter().filter(|x| x.task == "verify") {
            let c = centroid_of(agent, obs, rec.detection.as_ref().expect("a verification has its detection")).expect("a centroid");
            for r in &rejected {
                assert!(dist2(*r, c) >= SAME_OBJECT_M * SAME_OBJECT_M, "step {}: asked again about the object rejected at {r:?}", rec.step);
            }
            assert_eq!(x.answer, Some(false));
            rejected.push(c);
            asked += 1;
        }
    });
    assert!(parse_verify("No.").answer == Some(false));
    assert!(asked >= 2, "only {asked} verifications: the test checks nothing");
}

#[test]
fn an_unsure_answer_is_asked_again_only_when_due() {
    let reply = "Hard to say from here.";
    assert_eq!(parse_verify(reply).answer, None, "the reply must carry no yes/no");
    let mut unsure: Vec<((f64, f64), u32)> = Vec::new();
    let (mut asked, mut again) = (0u32, 0u32);
    episodes(Policy::Full, 6, 7, Some(reply), |agent, obs, rec| {
        if rec.step == 0 {
            unsure.clear();
        }
        for _ in rec.vlm.iter().filter(|x| x.task == "verify") {
            let c = centroid_of(agent, obs, rec.detection.as_ref().unwrap()).unwrap();
            for &(u, at) in &unsure {
                if dist2(u, c) < SAME_OBJECT_M * SAME_OBJECT_M {
                    assert!(
                        rec.step >= at + UNSURE_RETRY_STEPS,
                        "step {}: asked again {} steps after the unsure answer",
                        rec.step,
                        rec.step - at
                    );
                    again += 1;
                }
            }
            // The agent keeps it, due again after the stated number of steps.
            assert!(agent.unsure.iter().any(|&(u, until)| u == c && until == rec.step + UNSURE_RETRY_STEPS));
            unsure.push((c, rec.step));
            asked += 1;
        }
    });
    assert!(asked >= 2 && again >= 1, "{asked} verifications, {again} asked again when due: the test checks nothing");
}

#[test]
fn vlfm_keeps_its_object_cloud_every_step_and_stops_within_vlfms_radius_of_its_nearest_point() {
    let (mut approaching, mut seen_while_approaching, mut stops, mut within) = (0, 0, 0, 0);
    let mut was_approaching = false;
    episodes(Policy::Vlfm, 8, 2024, None, |agent, obs, rec| {
        // A stop ends the episode (its record's phase is Done) with the goal still held.
        let approach_stop = rec.action == Action::Stop && agent.vlfm_goal.is_some();
        let before = std::mem::replace(&mut was_approaching, rec.phase == Phase::GoalNavigation && !approach_stop);
        if rec.phase != Phase::GoalNavigation && !approach_stop {
            return;
        }
        approaching += 1;
        // VLFM detects on every frame, the approach included: a step that began approaching.
        seen_while_approaching += (before && rec.detection.is_some()) as usize;
        let g = rec.goal.expect("an approach step names its goal point");
        // The goal is the cloud's nearest point, held while it moves less than 0.5 m.
        let near = agent.cloud.xy().iter().map(|&(x, y)| ((x - g[0]).powi(2) + (y - g[1]).powi(2)).sqrt()).fold(f64::INFINITY, f64::min);
        assert!(near <= 0.5, "step {}: the goal is {near} m from the cloud", rec.step);
        if rec.action == Action::Stop {
            stops += 1;
            let p = obs.odometry;
            let d = ((p.x - g[0]).powi(2) + (p.y - g[1]).powi(2)).sqrt();
            // Within VLFM's stop radius, or at the reachable cell nearest the point.
            assert!(
                d <= agent.cfg.approach.near_m + agent.cfg.navigator.goal_tolerance_m,
                "step {}: stopped {d} m from the goal",
                rec.step
            );
            within += (d < crate::core::object_cloud::STOP_RADIUS_M) as usize;
        }
    });
    assert!(
        approaching > 20 && seen_while_approaching > 0 && stops > 2 && within > 0,
        "{approaching} {seen_while_approaching} {stops} {within}"
    );
}
