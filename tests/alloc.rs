//! Allocation-free hot paths, counted by a global allocator that tallies this
//! thread's allocations: once warmed up, the per-step mapping stages (obstacle map and
//! explored cone, frontiers, value-map fusion) and the planner allocate nothing — every
//! buffer keeps its capacity, so only a buffer outgrowing its largest size so far
//! allocates (a doubling, a handful of times per episode at most). The whole
//! agent step's count is printed (`cargo test --test alloc -- --nocapture`): what remains
//! there is per-step records and VLM request text, not map work.

use histnav::core::agent::{Agent, Policy};
use histnav::core::frontier::Frontiers;
use histnav::core::grid::ChangeLog;
use histnav::core::obstacle_map::ObstacleMap;
use histnav::core::planner::Planner;
use histnav::core::prompt::Prompts;
use histnav::core::value_map::ValueMap;
use histnav::eval::config::RunConfig;
use histnav::eval::episodes::{generate_with, EpisodeSpec};
use histnav::math::Pose2;
use histnav::oracle::env::{CameraSpec, Env, Observation};
use histnav::run::builtin_world::builtin_env;
use histnav::run::drive;
use histnav::run::oracle_set::OracleSet;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Arc;

struct Counting;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards every call to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(p, l, n) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocs() -> u64 {
    ALLOCS.with(|c| c.get())
}

/// Wraps an environment and keeps every observation it returns.
struct Keep<E: Env> {
    inner: E,
    seen: Vec<Observation>,
}

impl<E: Env> Env for Keep<E> {
    fn camera(&self) -> CameraSpec {
        self.inner.camera()
    }
    fn reset(&mut self) -> Result<Observation, histnav::oracle::env::EnvError> {
        let o = self.inner.reset()?;
        self.seen.push(o.clone());
        Ok(o)
    }
    fn step(&mut self, a: histnav::task::action::Action) -> Result<Observation, histnav::oracle::env::EnvError> {
        let o = self.inner.step(a)?;
        self.seen.push(o.clone());
        Ok(o)
    }
    fn measures(&self) -> histnav::oracle::env::EpisodeMeasures {
        self.inner.measures()
    }
    fn true_pose(&self) -> Pose2 {
        self.inner.true_pose()
    }
}

/// The observations of one `full` episode (the agent's own path through a builtin house):
/// the first of builtin houses without out-of-place objects that lasts over 100 steps (a
/// short one would leave too few steps past the warm-up to mean anything).
fn episode_frames(cfg: &RunConfig) -> (EpisodeSpec, Vec<Observation>) {
    let prompts = Arc::new(Prompts::default());
    for spec in generate_with(8, 2024, Some(0.0)).episodes {
        let (env, _) = builtin_env(cfg, &spec);
        let mut env = Keep { inner: env, seen: Vec::new() };
        let mut o = OracleSet::new(cfg, &spec.id).unwrap();
        drive(cfg, &prompts, &spec, &mut env, o.borrow(cfg), |_, _| Ok(())).unwrap();
        if env.seen.len() > 100 {
            return (spec, env.seen);
        }
    }
    panic!("none of 8 episodes lasted over 100 steps");
}

#[test]
fn mapping_stages_and_planning_allocate_nothing_per_step() {
    let prompts = Prompts::default();
    let mut cfg = RunConfig::new(Policy::Full, CameraSpec::with_resolution(160, 120), &prompts, 0);
    cfg.agent.map.size = 500;
    cfg.max_steps = 200;
    let (_, frames) = episode_frames(&cfg);
    let a = &cfg.agent;
    let cam = cfg.camera;
    let mut map = ObstacleMap::new(a.map, a.obstacle);
    let mut fr = Frontiers::new(a.map, a.frontier);
    let mut values = ValueMap::new(a.map, a.value_map);
    let mut planner = Planner::new(a.map.cells());
    let mut log = ChangeLog::default();
    let mut targets: Vec<u32> = Vec::new();
    let fov = 79f32.to_radians();
    // Warm-up: the buffers reach their working sizes on the first steps of the episode;
    // from the end of the first quarter on, a step must not allocate at all.
    let warm = frames.len() / 4;
    let mut per_stage = [0u64; 4];
    let mut steps_allocating = 0;
    for (k, obs) in frames.iter().enumerate() {
        let p = obs.odometry;
        let t0 = allocs();
        map.update(&obs.frame, &cam, &p, &mut log);
        let t1 = allocs();
        fr.update(&map, map.dirty.unwrap());
        let t2 = allocs();
        values.project_cone(&map.cone, fov, 0.5, &mut log);
        values.project_sector(p.x, p.y, p.yaw, std::f64::consts::PI, 0.2, &mut log);
        let t3 = allocs();
        targets.clear();
        targets.extend(fr.list.iter().map(|f| f.cell));
        planner.plan(&map, map.geo.cell(p.x, p.y).unwrap(), a.navigator.margin_cells, &targets);
        planner.finish();
        let t4 = allocs();
        log.clear();
        if k >= warm {
            for (s, d) in per_stage.iter_mut().zip([t1 - t0, t2 - t1, t3 - t2, t4 - t3]) {
                *s += d;
            }
            steps_allocating += (t4 > t0) as usize;
        }
    }
    let steps = frames.len() - warm;
    println!(
        "allocations over {steps} warm steps: obstacle map {}, frontiers {}, value map {}, planner {} ({steps_allocating} steps allocated at all)",
        per_stage[0], per_stage[1], per_stage[2], per_stage[3]
    );
    // The obstacle map and the value map own fixed-size buffers: never.
    assert_eq!((per_stage[0], per_stage[2]), (0, 0), "obstacle map / value map allocated after warm-up");
    // Frontiers and planner keep growable scratch buffers: capacity doublings only, never
    // a per-step allocation.
    assert!(steps_allocating <= 3, "{steps_allocating} of {steps} steps allocated: a per-step allocation crept into a hot path");
}

#[test]
fn whole_agent_step_allocations_are_counted() {
    // Not an assertion on a budget: the count is printed for docs/performance.md. It only
    // checks the counter sees the agent (a step renders a prompt, so it allocates).
    let prompts = Arc::new(Prompts::default());
    let mut cfg = RunConfig::new(Policy::Full, CameraSpec::with_resolution(160, 120), &prompts, 0);
    cfg.agent.map.size = 500;
    cfg.max_steps = 200;
    let (spec, frames) = episode_frames(&cfg);
    let mut o = OracleSet::new(&cfg, &spec.id).unwrap();
    let mut agent = Agent::new(cfg.agent.clone(), spec.target, cfg.camera, prompts.clone());
    let mut oracles = o.borrow(&cfg);
    let warm = frames.len() / 4;
    let mut total = 0;
    for (k, obs) in frames.iter().enumerate() {
        let t = allocs();
        let rec = agent.step(obs, &mut oracles).unwrap_or_else(|e| panic!("step {k} of {}: {e}", frames.len()));
        if k >= warm {
            total += allocs() - t;
        }
        if rec.action == histnav::task::action::Action::Stop {
            break;
        }
    }
    let per_step = total as f64 / (frames.len() - warm) as f64;
    println!("whole agent step (simulated oracles included): {per_step:.1} allocations per step");
    assert!(per_step > 0.0);
}
