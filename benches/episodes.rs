//! Whole builtin episodes on one core: steps per second per policy, where a step's time
//! goes (the env: physics and the renderer; each oracle; the agent, which is the rest, and
//! within it each of `Agent::step`'s seven stages, the oracles' time apart), and whether a
//! step costs more late in an episode than early (per 100-step band).
//!
//! Run: `cargo bench --bench episodes` (figures printed, never asserted;
//! docs/performance.md). `EPISODES_N=40`, `EPISODES_BIG_N=4` and `EPISODES_LONG_N=100`
//! change the set sizes (the last: the set whose 500-step episodes the bands compare);
//! `EPISODES_LONG_ROUNDS=5` is how many times those episodes run again for the bands'
//! medians.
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
use histnav::eval::episodes::{generate, EpisodeSpec};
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
    /// Shared, so that the drive's callback reads it while the drive holds the env.
    nanos: std::rc::Rc<std::cell::Cell<u64>>,
}

impl<E: Env> Env for Timed<E> {
    fn camera(&self) -> CameraSpec {
        self.inner.camera()
    }
    fn reset(&mut self) -> Result<Observation, EnvError> {
        let t = Instant::now();
        let r = self.inner.reset();
        self.nanos.set(self.nanos.get() + t.elapsed().as_nanos() as u64);
        r
    }
    fn step(&mut self, action: Action) -> Result<Observation, EnvError> {
        let t = Instant::now();
        let r = self.inner.step(action);
        self.nanos.set(self.nanos.get() + t.elapsed().as_nanos() as u64);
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

/// A 100-step band: its steps, their seconds, the agent's seconds of them (the env's and
/// the oracles' apart), and those by stage of `Agent::step`.
#[derive(Clone, Default)]
struct Band {
    steps: u64,
    wall: f64,
    agent: f64,
    stages: [f64; Stage::ALL.len()],
}

impl Band {
    fn add(&mut self, o: &Band) {
        self.steps += o.steps;
        self.wall += o.wall;
        self.agent += o.agent;
        for (a, b) in self.stages.iter_mut().zip(&o.stages) {
            *a += b;
        }
    }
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
    /// Per 100-step band of the episodes: (steps, seconds, the agent's seconds: the
    /// env's and the oracles' apart).
    bands: Vec<Band>,
    /// The same, over only the episodes that ran 500 steps or more, so that every band
    /// holds the same episodes and a later band can be compared with an earlier one.
    long_bands: Vec<Band>,
    /// The episodes that ran 500 steps or more.
    long: Vec<EpisodeSpec>,
    episodes: usize,
    /// Building the episode's world, oracles and env before its first step, seconds.
    setup: f64,
    /// The renderer alone, drawing the same poses again one after another (the same
    /// frames: the renderer is a pure function of the pose), seconds.
    render_alone: f64,
    frames: u64,
}

fn measure(policy: Policy, w: u32, h: u32, n: usize, max_steps: Option<u32>) -> Figures {
    measure_episodes(policy, w, h, &generate(n, 2024).episodes, max_steps)
}

fn measure_episodes(policy: Policy, w: u32, h: u32, episodes: &[EpisodeSpec], max_steps: Option<u32>) -> Figures {
    let prompts = Arc::new(Prompts::default());
    let options = RunOptions { resolution: Some([w, h]), max_steps, ..Default::default() };
    let cfg = options.config(policy, &prompts);
    let mut f = Figures::default();
    for spec in episodes {
        let t_setup = Instant::now();
        let mut o = OracleSet::new(&cfg, &spec.id).expect("the simulated oracles");
        let (env, _) = builtin_env(&cfg, spec);
        f.setup += t_setup.elapsed().as_secs_f64();
        let env_nanos = std::rc::Rc::new(std::cell::Cell::new(0u64));
        let mut env = Timed { inner: env, nanos: env_nanos.clone() };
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
        let mut last = (t0, 0u64, 0u64, [0.0; Stage::ALL.len()]);
        let mut step = 0usize;
        let mut bands: Vec<Band> = Vec::new();
        let mut poses = Vec::new();
        let (_, agent) = observe_stages(probe, || {
            drive_observed(&cfg, &prompts, spec, &mut env, layered.oracles(), |_, view| {
                poses.push(view.true_pose);
                let now = (Instant::now(), env_nanos.get(), clock.total(), stages.borrow().seconds);
                let band = step / 100;
                if bands.len() <= band {
                    bands.resize(band + 1, Band::default());
                }
                // The first call's time holds the reset and the agent's construction (the
                // setup, not a step's cost): the bands start at the second.
                if step > 0 {
                    let wall = (now.0 - last.0).as_secs_f64();
                    let others = (now.1 - last.1 + now.2 - last.2) as f64 * 1e-9;
                    let b = &mut bands[band];
                    b.steps += 1;
                    b.wall += wall;
                    b.agent += wall - others;
                    for ((into, now), then) in b.stages.iter_mut().zip(now.3).zip(last.3) {
                        *into += now - then;
                    }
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
        let add = |into: &mut Vec<Band>| {
            into.resize(into.len().max(bands.len()), Band::default());
            for (i, b) in bands.iter().enumerate() {
                into[i].add(b);
            }
        };
        add(&mut f.bands);
        if step >= 500 {
            add(&mut f.long_bands);
            f.long.push(spec.clone());
        }
        f.steps += step as u64;
        f.episodes += 1;
        f.env += env_nanos.get() as f64 * 1e-9;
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
    println!("{label:<26} ms per step by band, the {} episodes of 500 steps or more (steps): {}", f.long.len(), band_list(&f.long_bands));
    if let (Some(r), Some(a)) = (late_over_early(&f.long_bands, whole), late_over_early(&f.long_bands, agent)) {
        println!("{label:<26} those episodes' steps 400–499 over steps 0–99: {r:.2}× the whole step, {a:.2}× the agent's part");
    }
    println!("{label:<26} setup (world, oracles, env) {:.2} ms per episode", 1e3 * f.setup / f.episodes.max(1) as f64);
}

/// A band's whole step: the env, the oracles and the agent.
fn whole(b: &Band) -> f64 {
    b.wall
}

/// A band's agent part: the step less the env's and the oracles' time (what the target
/// is about: the env's frame costs what the view holds, not what the agent remembers).
fn agent(b: &Band) -> f64 {
    b.agent
}

/// Steps 400–499's time per step over steps 0–99's (the part `part` picks), None without
/// both bands.
fn late_over_early(bands: &[Band], part: fn(&Band) -> f64) -> Option<f64> {
    match (bands.first(), bands.get(4)) {
        (Some(b0), Some(b4)) if b0.steps > 0 && b4.steps > 0 => Some((part(b4) / b4.steps as f64) / (part(b0) / b0.steps as f64)),
        _ => None,
    }
}

/// The long episodes again, `rounds` times: each band's ms per step (whole and the
/// agent's part) and the late-over-early ratios per round, and their medians. One run's
/// bands are seconds apart, so a busy minute of a shared machine can land in one band and
/// not another; the episodes are the same every round (the run is deterministic), so the
/// median over rounds is what the steps cost, not what the minute did.
fn band_rounds(label: &str, long: &[EpisodeSpec], rounds: usize) {
    if long.is_empty() || rounds == 0 {
        return;
    }
    let mut per_band: Vec<[Vec<f64>; 2]> = Vec::new();
    let mut ratios: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
    // Per stage, per band: ms per step, one per round.
    let mut per_stage: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); 5]; Stage::ALL.len()];
    for _ in 0..rounds {
        let f = measure_episodes(Policy::Full, 160, 120, long, None);
        for (i, b) in f.long_bands.iter().enumerate() {
            if per_band.len() <= i {
                per_band.resize(i + 1, [Vec::new(), Vec::new()]);
            }
            if b.steps > 0 {
                per_band[i][0].push(1e3 * whole(b) / b.steps as f64);
                per_band[i][1].push(1e3 * agent(b) / b.steps as f64);
                for (k, s) in b.stages.iter().enumerate().filter(|_| i < 5) {
                    per_stage[k][i].push(1e3 * s / b.steps as f64);
                }
            }
        }
        ratios[0].extend(late_over_early(&f.long_bands, whole));
        ratios[1].extend(late_over_early(&f.long_bands, agent));
    }
    let medians: Vec<String> = per_band
        .iter_mut()
        .enumerate()
        .filter(|(_, v)| !v[0].is_empty())
        .map(|(i, [w, a])| format!("{}–{}: {:.3} ({:.3})", i * 100, i * 100 + 99, median(w), median(a)))
        .collect();
    println!(
        "{label:<26} the {} long episodes again, {rounds} rounds, median ms per step by band, whole step (agent's part): {}",
        long.len(),
        medians.join(", ")
    );
    for (name, r) in ["whole step", "agent's part"].iter().zip(&mut ratios) {
        let listed: Vec<String> = r.iter().map(|x| format!("{x:.2}")).collect();
        // Listed in round order first: the median may sort them.
        let m = median(r);
        println!("{label:<26} steps 400–499 over steps 0–99, {name}, per round: {}; median {m:.2}×", listed.join(", "));
    }
    // Which stages grow: each stage's median ms per step in the first band and the fifth.
    let grown: Vec<String> = Stage::ALL
        .iter()
        .map(|s| {
            let v = &mut per_stage[s.index()];
            let (first, fifth) = (median(&mut v[0]), median(&mut v[4]));
            format!("{} {first:.3} → {fifth:.3}", s.name())
        })
        .collect();
    println!("{label:<26} by stage, median ms per step, steps 0–99 → 400–499: {}", grown.join(", "));
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let k = v.len() / 2;
    if v.len() % 2 == 1 {
        v[k]
    } else {
        (v[k - 1] + v[k]) / 2.0
    }
}

fn band_list(bands: &[Band]) -> String {
    let per: Vec<String> = bands
        .iter()
        .enumerate()
        .filter(|(_, b)| b.steps > 0)
        .map(|(i, b)| format!("{}–{}: {:.2} ms ({})", i * 100, i * 100 + 99, 1e3 * b.wall / b.steps as f64, b.steps))
        .collect();
    per.join(", ")
}

fn main() {
    let n: usize = std::env::var("EPISODES_N").ok().and_then(|v| v.parse().ok()).unwrap_or(20);
    let big: usize = std::env::var("EPISODES_BIG_N").ok().and_then(|v| v.parse().ok()).unwrap_or(3);
    let long: usize = std::env::var("EPISODES_LONG_N").ok().and_then(|v| v.parse().ok()).unwrap_or(60);
    let rounds: usize = std::env::var("EPISODES_LONG_ROUNDS").ok().and_then(|v| v.parse().ok()).unwrap_or(5);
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
    band_rounds(&format!("full 160×120, {long} eps"), &f.long, rounds);
}
