//! Whole builtin episodes on one core: steps per second per policy, where a step's time
//! goes (the env: physics and the renderer; each oracle; the agent, which is the rest, and
//! within it each of `Agent::step`'s seven stages, the oracles' time apart), and whether a
//! step costs more late in an episode than early (per 100-step band).
//!
//! Run: `cargo bench --bench episodes` (figures printed, never asserted;
//! docs/performance.md). `EPISODES_N=40`, `EPISODES_BIG_N=4` and `EPISODES_LONG_N=100`
//! change the set sizes (the last: the set whose 500-step episodes the bands compare).
//!
//! The timing wraps what the run itself uses — the builtin env and the configured oracle
//! set behind the same drive — in an env that times its calls and a layer that times each
//! oracle's answers, so the steps are the steps `histnav run` takes. The agent's stages
//! are timed by a stage probe (`histnav::core::agent::stages`: the agent announces each
//! stage, the probe reads the clock; nothing reaches the step).

#![allow(clippy::disallowed_methods, reason = "a bench measures time")]

use histnav::core::agent::{observe_stages, Policy, Stage};
use histnav::core::prompt::Prompts;
use histnav::eval::config::RunOptions;
use histnav::eval::episodes::generate;
use histnav::math::Pose2;
use histnav::oracle::env::{CameraSpec, Env, EnvError, EpisodeMeasures, Observation, TopDown};
use histnav::oracle::layer::{Exchange, Layer, LayeredOracles, Request};
use histnav::oracle::OracleKind;
use histnav::run::builtin_world::builtin_env;
use histnav::run::drive::drive_observed;
use histnav::run::oracle_set::OracleSet;
use histnav::task::Action;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// An env that adds up the time its calls take.
struct Timed<E> {
    inner: E,
    nanos: u64,
}

impl<E: Env> Env for Timed<E> {
    fn camera(&self) -> CameraSpec {
        self.inner.camera()
    }
    fn reset(&mut self) -> Result<Observation, EnvError> {
        let t = Instant::now();
        let r = self.inner.reset();
        self.nanos += t.elapsed().as_nanos() as u64;
        r
    }
    fn step(&mut self, action: Action) -> Result<Observation, EnvError> {
        let t = Instant::now();
        let r = self.inner.step(action);
        self.nanos += t.elapsed().as_nanos() as u64;
        r
    }
    fn measures(&self) -> EpisodeMeasures {
        self.inner.measures()
    }
    fn true_pose(&self) -> Pose2 {
        self.inner.true_pose()
    }
    fn top_down(&self) -> Option<Arc<TopDown>> {
        self.inner.top_down()
    }
    fn done(&self) -> bool {
        self.inner.done()
    }
}

/// A layer that adds up each oracle's time (the memo inside the drive answers repeats
/// before they reach it, as in a run).
#[derive(Default)]
struct Clock {
    nanos: [AtomicU64; 4],
}

impl Layer for Clock {
    fn around<X: Exchange>(&self, _: &Request, call: impl FnOnce() -> Result<X::Answer, X::Error>) -> Result<X::Answer, X::Error> {
        let t = Instant::now();
        let r = call();
        self.nanos[X::KIND.index()].fetch_add(t.elapsed().as_nanos() as u64, Ordering::Relaxed);
        r
    }
}

impl Clock {
    fn total(&self) -> u64 {
        self.nanos.iter().map(|n| n.load(Ordering::Relaxed)).sum()
    }
}

/// The stage probe's clock: each stage's time, less the oracles' time within it.
#[derive(Default)]
struct StageClock {
    seconds: [f64; Stage::ALL.len()],
    current: Option<(Stage, Instant, u64)>,
}

/// One policy's figures over a set.
#[derive(Default)]
struct Figures {
    steps: u64,
    wall: f64,
    env: f64,
    oracles: [f64; 4],
    /// Per stage of `Agent::step`, seconds, the oracles' time apart.
    stages: [f64; Stage::ALL.len()],
    /// Per 100-step band of the episodes: (steps, seconds).
    bands: Vec<(u64, f64)>,
    /// The same, over only the episodes that ran 500 steps or more, so that every band
    /// holds the same episodes and a later band can be compared with an earlier one.
    long_bands: Vec<(u64, f64)>,
    long_episodes: usize,
    episodes: usize,
    /// Building the episode's world, oracles and env before its first step, seconds.
    setup: f64,
    /// The renderer alone, drawing the same poses again one after another (the same
    /// frames: the renderer is a pure function of the pose), seconds.
    render_alone: f64,
    frames: u64,
}

fn measure(policy: Policy, w: u32, h: u32, n: usize, max_steps: Option<u32>) -> Figures {
    let prompts = Arc::new(Prompts::default());
    let options = RunOptions { resolution: Some([w, h]), max_steps, ..Default::default() };
    let cfg = options.config(policy, &prompts);
    let set = generate(n, 2024);
    let mut f = Figures::default();
    for spec in &set.episodes {
        let t_setup = Instant::now();
        let mut o = OracleSet::new(&cfg, &spec.id).expect("the simulated oracles");
        let (env, _) = builtin_env(&cfg, spec);
        f.setup += t_setup.elapsed().as_secs_f64();
        let mut env = Timed { inner: env, nanos: 0 };
        let clock = Arc::new(Clock::default());
        let stages = std::rc::Rc::new(std::cell::RefCell::new(StageClock::default()));
        let probe = {
            let (clock, stages) = (clock.clone(), stages.clone());
            Box::new(move |next: Option<Stage>| {
                let (now, oracles) = (Instant::now(), clock.total());
                let mut st = stages.borrow_mut();
                if let Some((stage, since, oracles_then)) = st.current {
                    let spent = (now - since).as_secs_f64() - (oracles - oracles_then) as f64 * 1e-9;
                    st.seconds[stage.index()] += spent;
                }
                st.current = next.map(|s| (s, now, oracles));
            })
        };
        let mut layered = LayeredOracles::new(&*clock, o.borrow(&cfg));
        let t0 = Instant::now();
        let mut last = t0;
        let mut step = 0usize;
        let mut bands: Vec<(u64, f64)> = Vec::new();
        let mut poses = Vec::new();
        let (_, agent) = observe_stages(probe, || {
            drive_observed(&cfg, &prompts, spec, &mut env, layered.oracles(), |_, view| {
                poses.push(view.true_pose);
                let now = Instant::now();
                let band = step / 100;
                if bands.len() <= band {
                    bands.resize(band + 1, (0, 0.0));
                }
                // The first call's time holds the reset and the agent's construction (the
                // setup, not a step's cost): the bands start at the second.
                if step > 0 {
                    bands[band].0 += 1;
                    bands[band].1 += (now - last).as_secs_f64();
                }
                last = now;
                step += 1;
                Ok(())
            })
        })
        .expect("the episode runs");
        for (into, s) in f.stages.iter_mut().zip(stages.borrow().seconds) {
            *into += s;
        }
        // As `run_set` does: the maps, cleared, go to the next episode's agent (the
        // clearing is counted here, the drive's taking them in its first step).
        histnav::run::map_pool::give_back(agent);
        f.wall += t0.elapsed().as_secs_f64();
        let add = |into: &mut Vec<(u64, f64)>| {
            into.resize(into.len().max(bands.len()), (0, 0.0));
            for (i, (n, s)) in bands.iter().enumerate() {
                into[i].0 += n;
                into[i].1 += s;
            }
        };
        add(&mut f.bands);
        if step >= 500 {
            add(&mut f.long_bands);
            f.long_episodes += 1;
        }
        f.steps += step as u64;
        f.episodes += 1;
        f.env += env.nanos as f64 * 1e-9;
        for k in OracleKind::ALL {
            f.oracles[k.index()] += clock.nanos[k.index()].load(Ordering::Relaxed) as f64 * 1e-9;
        }
        // The env renders each pose the agent saw; drawing them again, nothing else
        // running, says what the frames cost in themselves.
        let scene = spec.scene();
        let mut renderer = histnav::sim::render::Renderer::new();
        let mut frame = histnav::oracle::frame::Frame::blank(w, h);
        let t = Instant::now();
        for p in &poses {
            renderer.render(&scene, &cfg.camera, p, &mut frame);
        }
        f.render_alone += t.elapsed().as_secs_f64();
        f.frames += poses.len() as u64;
    }
    f
}

fn report(label: &str, f: &Figures) {
    let share = |s: f64| 100.0 * s / f.wall;
    let oracles: f64 = f.oracles.iter().sum();
    let agent = f.wall - f.env - oracles;
    println!(
        "{label:<26} {:>6} steps {:>7.0} steps/s   env {:>4.1} %   agent {:>4.1} %   oracles {:>4.1} % (vlm {:.1}, detector {:.1}, segmenter {:.1}, pointnav {:.1})",
        f.steps,
        f.steps as f64 / f.wall,
        share(f.env),
        share(agent),
        share(oracles),
        share(f.oracles[0]),
        share(f.oracles[1]),
        share(f.oracles[2]),
        share(f.oracles[3]),
    );
}

/// The agent's time by stage, ms per step (the oracles' time apart), and what is left of
/// the agent's share outside the stages (the drive between steps: the memo, the step
/// record's bookkeeping, the callback).
fn stages(label: &str, f: &Figures) {
    let per = |s: f64| 1e3 * s / f.steps.max(1) as f64;
    let agent = f.wall - f.env - f.oracles.iter().sum::<f64>();
    let listed: Vec<String> = Stage::ALL.iter().map(|s| format!("{} {:.3}", s.name(), per(f.stages[s.index()]))).collect();
    println!(
        "{label:<26} agent ms per step by stage (oracles apart): {}; outside the stages {:.3}",
        listed.join(", "),
        per(agent - f.stages.iter().sum::<f64>())
    );
}

fn frames(label: &str, f: &Figures) {
    println!(
        "{label:<26} the env {:.3} ms per step; the renderer alone on the same poses {:.3} ms per frame",
        1e3 * f.env / f.steps as f64,
        1e3 * f.render_alone / f.frames.max(1) as f64
    );
}

fn bands(label: &str, f: &Figures) {
    println!("{label:<26} ms per step by band, every episode (steps): {}", band_list(&f.bands));
    println!(
        "{label:<26} ms per step by band, the {} episodes of 500 steps or more (steps): {}",
        f.long_episodes,
        band_list(&f.long_bands)
    );
    if let (Some((n0, s0)), Some((n4, s4))) = (f.long_bands.first(), f.long_bands.get(4)) {
        println!("{label:<26} those episodes' steps 400–499 over steps 0–99: {:.2}×", (s4 / *n4 as f64) / (s0 / *n0 as f64));
    }
    println!("{label:<26} setup (world, oracles, env) {:.2} ms per episode", 1e3 * f.setup / f.episodes.max(1) as f64);
}

fn band_list(bands: &[(u64, f64)]) -> String {
    let per: Vec<String> = bands
        .iter()
        .enumerate()
        .filter(|(_, (n, _))| *n > 0)
        .map(|(i, (n, s))| format!("{}–{}: {:.2} ms ({n})", i * 100, i * 100 + 99, 1e3 * s / *n as f64))
        .collect();
    per.join(", ")
}

fn main() {
    let n: usize = std::env::var("EPISODES_N").ok().and_then(|v| v.parse().ok()).unwrap_or(20);
    let big: usize = std::env::var("EPISODES_BIG_N").ok().and_then(|v| v.parse().ok()).unwrap_or(3);
    let long: usize = std::env::var("EPISODES_LONG_N").ok().and_then(|v| v.parse().ok()).unwrap_or(60);
    println!("one core, builtin:{n}@2024 at 160×120 (each policy), builtin:{big}@2024 at 640×480 (full)");
    let mut full = None;
    for policy in [Policy::Full, Policy::NoHistory, Policy::Fbe, Policy::Vlfm] {
        let f = measure(policy, 160, 120, n, None);
        report(&format!("{policy} 160×120"), &f);
        stages(&format!("{policy} 160×120"), &f);
        if policy == Policy::Full {
            full = Some(f);
        }
    }
    let f = measure(Policy::Full, 640, 480, big, None);
    report("full 640×480", &f);
    stages("full 640×480", &f);
    frames("full 640×480", &f);
    let f = full.expect("the full policy ran");
    frames("full 160×120", &f);
    // Per-step cost over the episode and the setup: the full policy with the 500-step
    // limit (the default) on a set large enough to hold episodes that run to the limit
    // (most succeed in under 200 steps).
    let f = measure(Policy::Full, 160, 120, long, None);
    bands(&format!("full 160×120, {long} eps"), &f);
}
