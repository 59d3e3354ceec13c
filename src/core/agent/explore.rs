//! Exploration (paper §II-B, §II-C): the VLM's direction scores projected onto the value
//! map (Eq. 1–3), the frontier choice by value then distance, the paper's action-history
//! fallback, and the flip-flop commitment (ours, not the paper's).

use super::{dist2, Agent, AgentError, FallbackEvent, Phase, Policy, VlmExchange};
use crate::core::frontier;
use crate::core::history;
use crate::core::navigator::NavOutcome;
use crate::core::value_map::VLFM_WAYPOINT_RADIUS_M;

/// VLFM keeps the last frontier while its value is above the value it had less this
/// (`curr_value + 0.01 > self._last_value`, `ITMPolicyV2._get_best_frontier`).
const VLFM_STICK_MARGIN: f32 = 0.01;
/// How near a frontier must be to the last one pursued to count as it
/// (`closest_point_within_threshold(…, threshold=0.5)`), metres.
const VLFM_STICK_RADIUS_M: f64 = 0.5;
use crate::math::{cos, sin, PI};
use crate::oracle::frame::Frame;
use crate::oracle::pointnav::PointNavPolicy;
use crate::oracle::vlm::parse::{parse_scores, parse_similarity, ParseStatus, Scores};
use crate::oracle::vlm::{Vlm, VlmRequest};
use crate::oracle::{OracleError, Oracles};
use crate::task::Action;
use std::sync::Arc;

impl Agent {
    /// Stage 3: while initializing or exploring, the VLM's four direction scores for this
    /// frame (the prompt carries the last N actions unless the policy drops history),
    /// projected onto the value map.
    pub(super) fn score_directions(
        &mut self,
        frame: &Arc<Frame>,
        oracles: &mut Oracles<'_>,
        step: u32,
        vlm_log: &mut Vec<VlmExchange>,
    ) -> Result<(), AgentError> {
        let policy = self.cfg.policy;
        if policy == Policy::Vlfm && matches!(self.phase, Phase::Initialization | Phase::Exploration) {
            if let Some(vlm) = oracles.vlm.as_deref_mut() {
                self.score_similarity(frame, vlm, step, vlm_log)?;
            }
            return Ok(());
        }
        if policy.uses_vlm() && matches!(self.phase, Phase::Initialization | Phase::Exploration) {
            if let Some(vlm) = oracles.vlm.as_deref_mut() {
                let with_history = self.cfg.mechanisms().prompt_history;
                let n = self.cfg.history_len;
                let prompt = self.prompts.render_action_scores(self.target, with_history.then_some((&self.history, n)));
                let req = VlmRequest {
                    model: vlm.model().to_string(),
                    prompt,
                    template_sha256: self.prompts.action_scores.sha256.clone(),
                    images: vec![Arc::clone(frame)],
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
                        error: Some(error.to_string()),
                    }),
                }
            }
        }
        Ok(())
    }

    /// The `vlfm` baseline's stage 3: one target-similarity score for the frame (VLFM asks
    /// BLIP-2's image-text matching about the caption "Seems like there is a {target}
    /// ahead."; here the VLM is asked how well that caption fits), onto the view cone only.
    fn score_similarity(
        &mut self,
        frame: &Arc<Frame>,
        vlm: &mut dyn Vlm,
        step: u32,
        vlm_log: &mut Vec<VlmExchange>,
    ) -> Result<(), AgentError> {
        let req = VlmRequest {
            model: vlm.model().to_string(),
            prompt: self.prompts.similarity.render(self.target, None),
            template_sha256: self.prompts.similarity.sha256.clone(),
            images: vec![Arc::clone(frame)],
            params: self.cfg.sampling,
        };
        let entry = match self.vlm_answer(vlm.query(&req), step)? {
            Ok(reply) => {
                let score = parse_similarity(&reply.text);
                if let Some(v) = score {
                    let fov = crate::math::deg(self.cam.hfov_deg) as f32;
                    self.values.project_cone_vlfm(&self.map.cone, fov, v as f32, &mut self.log);
                }
                VlmExchange {
                    task: "similarity".into(),
                    reply: reply.text,
                    status: Some(if score.is_some() { ParseStatus::Ok } else { ParseStatus::Unparseable }),
                    scores: Some(Scores { go_forward: score, ..Default::default() }),
                    answer: None,
                    error: None,
                }
            }
            Err(error) => VlmExchange {
                task: "similarity".into(),
                reply: String::new(),
                status: None,
                scores: None,
                answer: None,
                error: Some(error.to_string()),
            },
        };
        vlm_log.push(entry);
        Ok(())
    }

    pub(super) fn project_scores(&mut self, s: &Scores) {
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

    /// Whether repeating a forward move is still valid here: the last action did not
    /// collide, and the next 0.3 m ahead are free of obstacles and the agent-radius margin
    /// ends within the first 0.1 m (the agent may stand in it, but must be leaving it).
    pub(super) fn forward_is_valid(&self) -> bool {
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

    /// The frontiers not given up on (one the agent stood on without it going away is
    /// exhausted, and so is every frontier within 0.4 m of it).
    pub(super) fn open_frontiers(&self) -> impl Iterator<Item = &crate::core::frontier::Frontier> {
        self.frontiers.list.iter().filter(|f| !self.exhausted.iter().any(|e| dist2(*e, (f.x, f.y)) < 0.4 * 0.4))
    }

    /// The best reachable frontier for the policy ([`frontier::rank`]'s order); None when
    /// exploration is over. Values come first: the frontiers are grouped by value bucket,
    /// best first, and the planner is asked for the nearest reachable frontier of a group
    /// — so the search stops at the best group's nearest member instead of settling every
    /// frontier.
    pub(super) fn choose_frontier(&mut self) -> Option<(u32, (f64, f64))> {
        let uses_vlm = self.cfg.policy.uses_vlm();
        let vlfm = self.cfg.policy == Policy::Vlfm;
        // VLFM takes the highest-valued frontier (`sorted_pts[0]` of
        // `ITMPolicyV2._get_best_frontier`): no tie band, equal values only.
        let tie = if vlfm { 0.0 } else { self.cfg.value_tie };
        // Scratch buffers kept between steps: ranking allocates nothing.
        let mut ranked = std::mem::take(&mut self.candidates);
        let mut group = std::mem::take(&mut self.targets);
        ranked.clear();
        ranked.extend(self.open_frontiers().map(|f| {
            let value = uses_vlm.then(|| {
                if vlfm {
                    self.values.vlfm_waypoint_value(f.x, f.y, VLFM_WAYPOINT_RADIUS_M)
                } else {
                    self.values.value_around(f.x, f.y)
                }
            });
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
        if vlfm {
            choice = self.vlfm_stick(choice);
        }
        choice
    }

    /// VLFM's stickiness (`ITMPolicyV2._get_best_frontier`, vlfm/policy/itm_policy.py):
    /// the frontier pursued last — or the frontier nearest it within 0.5 m
    /// (`closest_point_within_threshold`) — is kept while its value now is above its value
    /// then less 0.01; the frontier chosen and its value are remembered for the next call.
    /// (VLFM's `AcyclicEnforcer` is not reimplemented: its `StateAction` defines `__hash__`
    /// but no `__eq__`, so a new state-action is never found in its set and it suppresses
    /// nothing.)
    fn vlfm_stick(&mut self, choice: Option<(u32, (f64, f64))>) -> Option<(u32, (f64, f64))> {
        let value = |a: &Self, (x, y): (f64, f64)| a.values.vlfm_waypoint_value(x, y, VLFM_WAYPOINT_RADIUS_M);
        let mut choice = choice;
        if let Some((last, last_value)) = self.vlfm_last {
            let cell_m = self.map.geo.cell_m;
            let near = self
                .open_frontiers()
                .map(|f| (dist2((f.x, f.y), last), f))
                .filter(|(d, _)| *d <= VLFM_STICK_RADIUS_M * VLFM_STICK_RADIUS_M)
                .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cell.cmp(&b.1.cell)))
                .map(|(_, f)| (f.cell, (f.x, f.y)));
            if let Some((cell, xy)) = near {
                let reachable = self.planner.cost_m(cell as usize, cell_m).is_some();
                if reachable && value(self, xy) + VLFM_STICK_MARGIN > last_value {
                    choice = Some((cell, xy));
                }
            }
        }
        self.vlfm_last = choice.map(|(_, xy)| (xy, value(self, xy)));
        choice
    }

    pub(super) fn explore_action(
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
            let mechanisms = self.cfg.mechanisms();
            let flip_flop = mechanisms.flip_flop && self.flip.observe(cell);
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
            if mechanisms.paper_fallback || mechanisms.flip_flop {
                let check = history::check(&self.history.records[self.explore_from.min(self.history.records.len())..]);
                let (rule, reason) = if flip_flop {
                    (Some("frontier_flip_flop"), "the exploration target alternated between two frontiers (A, B, A, B)".to_string())
                } else if mechanisms.paper_fallback && check.oscillating {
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
}
