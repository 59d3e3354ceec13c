//! The goal approach (paper §II-D): a target detection verified by the VLM, segmented,
//! back-projected onto the map, and approached through k-means waypoints; objects the VLM
//! rejected, or could not judge, are remembered.

use super::state::ApproachState;
use super::{centroid, dist2, Agent, AgentError, Phase, Policy, VlmExchange};
use crate::core::approach;
use crate::core::navigator::NavOutcome;
use crate::core::object_cloud;
use crate::core::verify_view;
use crate::oracle::detector::Detection;
use crate::oracle::frame::Frame;
use crate::oracle::pointnav::PointNavPolicy;
use crate::oracle::vlm::parse::parse_verify;
use crate::oracle::vlm::VlmRequest;
use crate::oracle::{OracleError, Oracles};
use crate::task::Action;
use std::sync::Arc;

/// Steps before an object whose verification was unparseable is asked about again.
pub(super) const UNSURE_RETRY_STEPS: u32 = 10;

/// A detection whose rough centroid lies within this of an object the VLM rejected (or
/// could not judge, until it is due again) is the same object: it is not asked about.
pub(super) const SAME_OBJECT_M: f64 = 0.75;

impl Agent {
    /// Stage 4: outside the approach, the best target detection in this frame — unless it
    /// is an object already rejected or not yet due again — is verified (VLM policies),
    /// segmented and turned into waypoints; a verified one starts the approach.
    pub(super) fn check_detections(
        &mut self,
        frame: &Arc<Frame>,
        oracles: &mut Oracles<'_>,
        step: u32,
        vlm_log: &mut Vec<VlmExchange>,
    ) -> Result<Option<Detection>, AgentError> {
        let oerr = |source: OracleError| AgentError::Oracle { step, source };
        let policy = self.cfg.policy;
        if policy == Policy::Vlfm {
            return self.vlfm_object_map(frame, oracles).map_err(oerr);
        }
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
                    self.rejected.iter().any(|r| dist2(*r, c) < SAME_OBJECT_M * SAME_OBJECT_M)
                        || self.unsure.iter().any(|&(u, until)| step < until && dist2(u, c) < SAME_OBJECT_M * SAME_OBJECT_M)
                });
                if !known_bad {
                    let centroid = centroid.expect("checked above");
                    detection = Some(det);
                    let verified = match (policy.verifies(), oracles.vlm.as_deref_mut()) {
                        (true, Some(vlm)) => {
                            let prompt = self.prompts.verify.render(self.target, None);
                            // The request shows which object to judge (core::verify_view).
                            let req = VlmRequest {
                                model: vlm.model().to_string(),
                                prompt,
                                template_sha256: self.prompts.verify.sha256.clone(),
                                images: verify_view::images(frame, det.bbox, self.cfg.verify_image),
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
                                        error: Some(error.to_string()),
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
        Ok(detection)
    }

    /// `vlfm`'s stage 4, as VLFM's `_update_object_map` runs it on every frame, in every
    /// phase: each target detection above the threshold is segmented and added to the
    /// object point cloud ([`crate::core::object_cloud`]; no verification), the cloud
    /// forgets far groups now seen up close, and a goal, when the cloud has one, starts
    /// (or keeps) the approach — after the initial turn, which VLFM finishes first.
    fn vlfm_object_map(&mut self, frame: &Arc<Frame>, oracles: &mut Oracles<'_>) -> Result<Option<Detection>, OracleError> {
        let dets = oracles.detector.detect(frame)?;
        let mut best: Option<Detection> = None;
        let before = self.cloud.len();
        for det in dets.iter().filter(|d| d.category == self.target && d.confidence > self.cfg.approach.detection_threshold) {
            let mask = oracles.segmenter.segment(frame, det.bbox)?;
            self.cloud.add(frame, &self.cam, &self.pose, &mask);
            if best.is_none_or(|b| det.confidence > b.confidence) {
                best = Some(*det);
            }
        }
        self.cloud.update_explored(&self.cam, &self.pose);
        if self.cloud.len() != before {
            self.object_points = self.cloud.xy();
        }
        self.vlfm_goal = self.cloud.goal(self.pose.x, self.pose.y);
        self.vlfm_near.clear();
        if let Some(g) = self.vlfm_goal {
            // The navigable cells near the goal point, nearest first: the approach drives
            // to the first the plan reaches (the point itself is on the object).
            let geo = self.map.geo;
            let r = self.cfg.approach.near_m;
            let rect = geo.rect_around(g.0, g.1, r);
            for j in rect.j0..=rect.j1 {
                for i in rect.i0..=rect.i1 {
                    let idx = j * geo.size + i;
                    let (x, y) = geo.center_ij(i, j);
                    let d2 = dist2((x, y), g);
                    if d2 <= r * r && self.map.is_navigable(idx) {
                        self.vlfm_near.push(((d2 * 1e6) as u64, idx as u32));
                    }
                }
            }
            self.vlfm_near.sort_unstable();
            let init_turning = self.phase == Phase::Initialization && self.init_left > 0;
            if !init_turning {
                self.phase = Phase::GoalNavigation;
            }
        } else if self.phase == Phase::GoalNavigation {
            self.enter_exploration();
        }
        Ok(best)
    }

    /// `vlfm`'s approach (VLFM's `_pointnav(goal, stop=True)`): stop within
    /// [`object_cloud::STOP_RADIUS_M`] of the goal point, else one step towards the nearest
    /// navigable cell near it that the plan reaches; at that cell, stop (VLFM's learned
    /// PointNav would go on pushing at the object). None — explore this step — when no
    /// cell near the goal is reachable yet.
    fn vlfm_approach_action(
        &mut self,
        frame: &Arc<Frame>,
        pn: &mut Option<&mut dyn PointNavPolicy>,
        goal: &mut Option<[f64; 2]>,
    ) -> Result<Option<Action>, OracleError> {
        let Some(g) = self.vlfm_goal else { return Ok(None) };
        *goal = Some([g.0, g.1]);
        if dist2((self.pose.x, self.pose.y), g).sqrt() < object_cloud::STOP_RADIUS_M {
            return Ok(Some(Action::Stop));
        }
        let cell_m = self.map.geo.cell_m;
        let Some(&(_, cell)) = self.vlfm_near.iter().find(|&&(_, c)| self.planner.cost_m(c as usize, cell_m).is_some()) else {
            return Ok(None);
        };
        let target = self.map.geo.center(cell as usize);
        Ok(Some(match self.navigate(frame, pn, target)? {
            NavOutcome::Act { action } => action,
            NavOutcome::Reached | NavOutcome::Unreachable => Action::Stop,
        }))
    }

    /// The approach action, or None to give up on this object.
    pub(super) fn approach_action(
        &mut self,
        frame: &Arc<Frame>,
        pn: &mut Option<&mut dyn PointNavPolicy>,
        goal: &mut Option<[f64; 2]>,
    ) -> Result<Option<Action>, OracleError> {
        if self.cfg.policy == Policy::Vlfm {
            return self.vlfm_approach_action(frame, pn, goal);
        }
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
