//! The builtin **simulated** environment: Habitat action semantics over a procedural house.
//!
//! `move_forward` moves 0.25 m in five 5 cm sub-steps; a sub-step that would bring the
//! agent's 0.18 m disc into a prism is retried along x alone and along y alone (sliding
//! along axis-aligned walls, as Habitat's navmesh `try_step` slides), else dropped.
//! Turns are exactly 30°. Odometry is relative to the start, optionally with seeded
//! random-walk noise. The step limit is 500.

use crate::math::{cos, deg, normal, sin, wrap_angle, Pose2};
use crate::oracle::env::{target_seen, CameraSpec, Env, EnvError, EpisodeMeasures, Observation};
use crate::oracle::frame::Frame;
use crate::sim::category::ObjectClass;
use crate::sim::render::Renderer;
use crate::sim::scene::{DistanceField, Scene, SUCCESS_RADIUS};
use crate::task::action::{Action, FORWARD_STEP_M, MAX_STEPS, TURN_DEG};
use crate::task::Category;
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

/// Odometry noise: standard deviations per executed motion.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct OdometryNoise {
    pub xy_m: f64,
    pub yaw_rad: f64,
}

pub struct BuiltinEnv {
    scene: Arc<Scene>,
    field: Arc<DistanceField>,
    cam: CameraSpec,
    target: Category,
    start: Pose2,
    pose: Pose2,
    drift: Pose2,
    noise: OdometryNoise,
    rng: ChaCha8Rng,
    renderer: Renderer,
    frame: Arc<Frame>,
    steps: u32,
    path_length: f64,
    called_stop: bool,
    geodesic_start: f64,
    /// The step at which target pixels were first in a frame (ground truth, for the
    /// failure causes; the agent never reads it).
    first_seen: Option<u32>,
    pub max_steps: u32,
}

impl BuiltinEnv {
    pub fn new(
        scene: Arc<Scene>,
        field: Arc<DistanceField>,
        cam: CameraSpec,
        target: Category,
        start: Pose2,
        noise: OdometryNoise,
        seed: u64,
    ) -> Self {
        let geodesic_start = field.at(&scene.nav, start.x, start.y);
        BuiltinEnv {
            frame: Arc::new(Frame::blank(cam.width, cam.height)),
            scene,
            field,
            cam,
            target,
            start,
            pose: start,
            drift: Pose2::default(),
            noise,
            rng: crate::math::derived_rng(seed, "odometry"),
            renderer: Renderer::new(),
            steps: 0,
            path_length: 0.0,
            called_stop: false,
            geodesic_start,
            first_seen: None,
            max_steps: MAX_STEPS,
        }
    }

    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    fn observe(&mut self) -> Observation {
        // Reuse the frame buffer when the agent no longer holds the previous one (the
        // drive lets it go before asking for the next). The renderer writes every pixel of
        // all three images (`a_frame_drawn_over_another_is_the_frame_drawn_afresh`), so
        // what the buffer held before never shows.
        if Arc::get_mut(&mut self.frame).is_none() {
            self.frame = Arc::new(Frame::blank(self.cam.width, self.cam.height));
        }
        let frame = Arc::get_mut(&mut self.frame).expect("unique after the check above");
        self.renderer.render(&self.scene, &self.cam, &self.pose, frame);
        if self.first_seen.is_none() {
            // Object pixels encode `1 << 24 | class << 16 | instance`: the top 16 bits
            // name the class.
            let class = (1u32 << 8) | ObjectClass::of(self.target).code() as u32;
            let shown = frame.semantic.as_ref().map_or(0, |s| s.iter().filter(|&&v| v >> 16 == class).count());
            if target_seen(shown, frame.width as usize * frame.height as usize) {
                self.first_seen = Some(self.steps);
            }
        }
        let rel = self.start.relative(&self.pose);
        let odometry = Pose2::new(rel.x + self.drift.x, rel.y + self.drift.y, wrap_angle(rel.yaw + self.drift.yaw));
        Observation { step: self.steps, frame: Arc::clone(&self.frame), odometry }
    }

    fn add_noise(&mut self) {
        if self.noise.xy_m > 0.0 || self.noise.yaw_rad > 0.0 {
            self.drift.x += self.noise.xy_m * normal(&mut self.rng);
            self.drift.y += self.noise.xy_m * normal(&mut self.rng);
            self.drift.yaw += self.noise.yaw_rad * normal(&mut self.rng);
        }
    }

    /// One forward move with sliding; returns true when something was hit.
    pub fn move_forward(&mut self) -> bool {
        let sub = 5;
        let (dx, dy) = (cos(self.pose.yaw) * FORWARD_STEP_M / sub as f64, sin(self.pose.yaw) * FORWARD_STEP_M / sub as f64);
        let mut collided = false;
        for _ in 0..sub {
            let (x, y) = (self.pose.x, self.pose.y);
            let candidates = [(x + dx, y + dy), (x + dx, y), (x, y + dy)];
            let mut moved = false;
            for (k, &(nx, ny)) in candidates.iter().enumerate() {
                if self.scene.disc_free(nx, ny) {
                    if k > 0 {
                        collided = true;
                    }
                    self.path_length += ((nx - x) * (nx - x) + (ny - y) * (ny - y)).sqrt();
                    self.pose.x = nx;
                    self.pose.y = ny;
                    moved = true;
                    break;
                }
            }
            if !moved {
                collided = true;
            }
        }
        collided
    }
}

impl Env for BuiltinEnv {
    fn camera(&self) -> CameraSpec {
        self.cam
    }

    fn reset(&mut self) -> Result<Observation, EnvError> {
        self.pose = self.start;
        self.drift = Pose2::default();
        self.steps = 0;
        self.path_length = 0.0;
        self.called_stop = false;
        self.first_seen = None;
        Ok(self.observe())
    }

    fn step(&mut self, action: Action) -> Result<Observation, EnvError> {
        if self.called_stop || self.steps >= self.max_steps {
            return Err(EnvError::EpisodeOver);
        }
        self.steps += 1;
        match action {
            Action::Stop => self.called_stop = true,
            Action::MoveForward => {
                self.move_forward();
                self.add_noise();
            }
            Action::TurnLeft => {
                self.pose.yaw = wrap_angle(self.pose.yaw + deg(TURN_DEG));
                self.add_noise();
            }
            Action::TurnRight => {
                self.pose.yaw = wrap_angle(self.pose.yaw - deg(TURN_DEG));
                self.add_noise();
            }
        }
        Ok(self.observe())
    }

    fn measures(&self) -> EpisodeMeasures {
        let euclid = self.scene.euclidean_to(self.target, self.pose.x, self.pose.y);
        let dtg = self.field.at(&self.scene.nav, self.pose.x, self.pose.y);
        EpisodeMeasures {
            success: self.called_stop && euclid <= SUCCESS_RADIUS,
            called_stop: self.called_stop,
            steps: self.steps,
            path_length: self.path_length,
            geodesic_start: self.geodesic_start,
            distance_to_goal: if dtg.is_finite() { dtg } else { euclid },
            euclidean_to_goal: euclid,
            target_first_seen: Some(self.first_seen),
        }
    }

    fn true_pose(&self) -> Pose2 {
        self.pose
    }
}
