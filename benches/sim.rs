//! Simulator and agent throughput: render frames/s at 640×480 and 160×120 (one core), and
//! whole-episode wall time for FBE and the paper's agent.
//!
//! Run: `cargo bench --bench sim`.

use histnav::core::agent::Policy;
use histnav::core::prompt::Prompts;
use histnav::eval::config::RunConfig;
use histnav::eval::episodes::generate;
use histnav::math::Pose2;
use histnav::oracle::env::CameraSpec;
use histnav::oracle::frame::Frame;
use histnav::run::builtin::run_builtin;
use histnav::sim::render::Renderer;
use histnav::sim::Scene;
use std::sync::Arc;

/// 30° between the bench's headings, written as 0.5236 rad since the first figures in
/// docs/performance.md: the views must stay the ones measured there.
#[allow(clippy::approx_constant)]
const HEADING_STEP: f64 = 0.5236;

fn main() {
    divan::main();
}

fn scene() -> Scene {
    Scene::generate(3)
}

#[divan::bench(args = [(640, 480), (160, 120)])]
fn render(bencher: divan::Bencher, (w, h): (u32, u32)) {
    let scene = scene();
    let cam = CameraSpec::with_resolution(w, h);
    let mut frame = Frame::blank(w, h);
    let mut r = Renderer::new();
    // A pose in the hallway looking along it (the deepest view of the house).
    let pose = Pose2::new(1.0, scene.house.rooms[0].rect.center().1, 0.0);
    let mut k = 0u32;
    bencher.bench_local(|| {
        k = k.wrapping_add(1);
        let p = Pose2::new(pose.x, pose.y, (k % 12) as f64 * HEADING_STEP);
        r.render(&scene, &cam, &p, &mut frame);
        divan::black_box(&frame.depth[0]);
    });
}

#[divan::bench(args = ["fbe", "full"], sample_count = 3, sample_size = 1)]
fn episode_640x480(bencher: divan::Bencher, policy: &str) {
    episode(bencher, policy, 640, 480);
}

#[divan::bench(args = ["fbe", "full"], sample_count = 5, sample_size = 1)]
fn episode_160x120(bencher: divan::Bencher, policy: &str) {
    episode(bencher, policy, 160, 120);
}

fn episode(bencher: divan::Bencher, policy: &str, w: u32, h: u32) {
    let prompts = Arc::new(Prompts::default());
    let cfg = RunConfig::new(policy.parse::<Policy>().unwrap(), CameraSpec::with_resolution(w, h), &prompts, 0);
    let set = generate(1, 101);
    bencher.bench_local(|| {
        let (r, _) = run_builtin(&cfg, &prompts, &set.episodes[0]).unwrap();
        divan::black_box(r.steps)
    });
}
