//! The conformance check of an environment (`histnav env check`): a short scripted probe
//! through any [`Env`] — a full spin, a turn back, forward steps until a collision — and
//! checks that its frames, poses, actions and measures agree with each other and with
//! docs/env-protocol.md, each with its figures, a verdict and, when it fails, the likely
//! cause in the env author's terms.
//!
//! The promise: an env that passes gives the agent's maps what they assume — z-depth in
//! metres under the declared pinhole camera, poses relative to the start (x forward, y
//! left, yaw counter-clockwise) that move as the actions say — and an env with one of the
//! usual bridge mistakes (depth along the ray, a flipped yaw, a wrong step, a wrong HFOV or
//! camera height, depth in millimetres) fails the check that names it.
//!
//! The probe ([`probe`]) does the I/O; [`analyse`] is a pure function of what it saw.

use crate::math::{atan2, cos, sin, wrap_angle, Pose2};
use crate::oracle::env::{CameraSpec, Env, EnvError, EpisodeMeasures, Observation};
use crate::sim::category::Semantic;
use crate::task::Action;

/// What an env declares about itself (its hello; the builtin world's constants).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Facts {
    pub camera: CameraSpec,
    pub forward_step_m: f64,
    pub turn_deg: f64,
    pub success_distance_m: f64,
}

/// One observation of the probe and the action that led to it (none for the reset).
#[derive(Debug, Clone)]
pub struct Seen {
    pub action: Option<Action>,
    pub obs: Observation,
}

/// What the probe saw: every observation, and the measures after its stop (None when the
/// env ended the episode before).
#[derive(Debug, Clone)]
pub struct Probe {
    pub seen: Vec<Seen>,
    pub measures: Option<EpisodeMeasures>,
}

/// A check's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    Pass,
    Fail,
    /// The env gives nothing to check (no semantics).
    Skipped,
}

/// One check: its name, verdict, the figures it rests on, and the likely cause of a
/// failure.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Check {
    pub name: &'static str,
    pub verdict: Verdict,
    pub figures: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cause: Option<String>,
}

/// How many actions the probe takes at most.
pub const MAX_PROBE_ACTIONS: usize = 64;

/// Drives the probe: reset, 12 left turns (a full spin at 30°), one right turn, then
/// forward steps — after a step that does not move a whole step (a collision), three left
/// turns (90°) and on — until it has 4 whole steps and one collision, or
/// [`MAX_PROBE_ACTIONS`]; then stop.
pub fn probe(env: &mut dyn Env, facts: &Facts) -> Result<Probe, EnvError> {
    let mut seen = vec![Seen { action: None, obs: env.reset()? }];
    let turns = (360.0 / facts.turn_deg.abs().max(1.0)).round().clamp(1.0, 36.0) as usize;
    let mut plan: Vec<Action> = std::iter::repeat_n(Action::TurnLeft, turns).chain([Action::TurnRight]).collect();
    plan.reverse();
    let (mut moved, mut collided) = (0, 0);
    let step = |env: &mut dyn Env, a: Action, seen: &mut Vec<Seen>| -> Result<bool, EnvError> {
        let obs = env.step(a)?;
        seen.push(Seen { action: Some(a), obs });
        Ok(!env.done())
    };
    while seen.len() <= MAX_PROBE_ACTIONS {
        let a = match plan.pop() {
            Some(a) => a,
            None if moved >= 4 && collided >= 1 => break,
            None => Action::MoveForward,
        };
        if !step(env, a, &mut seen)? {
            return Ok(Probe { seen, measures: None });
        }
        if a == Action::MoveForward {
            let [p, q] = [&seen[seen.len() - 2].obs.odometry, &seen[seen.len() - 1].obs.odometry];
            // A whole step (or a longer one: that is for `forward` to judge); anything
            // shorter met an obstacle.
            let d = (q.x - p.x).hypot(q.y - p.y);
            if d < facts.forward_step_m - 0.01 {
                collided += 1;
                plan.extend([Action::TurnLeft; 3]);
            } else {
                moved += 1;
            }
        }
    }
    env.step(Action::Stop)?;
    Ok(Probe { seen, measures: Some(env.measures()) })
}

fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

fn check(name: &'static str, pass: bool, figures: String, cause: impl FnOnce() -> String) -> Check {
    Check { name, verdict: if pass { Verdict::Pass } else { Verdict::Fail }, figures, cause: (!pass).then(cause) }
}

/// The five column bands floor heights are reported in, left to right.
const BANDS: [&str; 5] = ["left edge", "left", "centre", "right", "right edge"];

/// Every check, from what the probe saw.
pub fn analyse(facts: &Facts, p: &Probe) -> Vec<Check> {
    let [floor_check, height_check] = {
        // One pass over every frame's floor serves both floor checks.
        let medians = floor_medians(facts, p);
        [floor(&medians), camera_height(facts, &medians)]
    };
    vec![
        start_pose(p),
        turns(facts, p),
        forward(facts, p),
        depth_range(facts, p),
        floor_check,
        height_check,
        reprojection(facts, p),
        semantics(p),
        measures(facts, p),
    ]
}

fn start_pose(p: &Probe) -> Check {
    let o = p.seen[0].obs.odometry;
    let ok = o.x.abs() <= 1e-3 && o.y.abs() <= 1e-3 && o.yaw.abs() <= 1e-3;
    check("start pose", ok, format!("after reset: x {:.3} m, y {:.3} m, yaw {:.2}°", o.x, o.y, o.yaw.to_degrees()), || {
        "the pose after reset is not (0, 0, 0): poses are relative to the episode's start (docs/env-protocol.md)".into()
    })
}

/// The pose change of each step taken with `action`: (Δyaw, distance, direction of the move
/// relative to the heading before it).
fn deltas(p: &Probe, action: Action) -> Vec<(f64, f64, f64)> {
    p.seen
        .windows(2)
        .filter(|w| w[1].action == Some(action))
        .map(|w| {
            let (a, b) = (w[0].obs.odometry, w[1].obs.odometry);
            let (dx, dy) = (b.x - a.x, b.y - a.y);
            (wrap_angle(b.yaw - a.yaw), dx.hypot(dy), wrap_angle(atan2(dy, dx) - a.yaw))
        })
        .collect()
}

fn turns(facts: &Facts, p: &Probe) -> Check {
    let want = facts.turn_deg;
    let (left, right) = (deltas(p, Action::TurnLeft), deltas(p, Action::TurnRight));
    let mean = |v: &[(f64, f64, f64)]| v.iter().map(|d| d.0.to_degrees()).sum::<f64>() / v.len().max(1) as f64;
    let (l, r) = (mean(&left), mean(&right));
    let drift = left.iter().chain(&right).map(|d| d.1).fold(0.0, f64::max);
    let ok = (l - want).abs() <= 1.0 && (r + want).abs() <= 1.0 && drift <= 0.05 && !left.is_empty() && !right.is_empty();
    check(
        "turns",
        ok,
        format!("turn_left {l:+.1}°, turn_right {r:+.1}° (the hello: ±{want}°); the position moved ≤ {drift:.3} m"),
        || {
            if (l + want).abs() <= 1.0 && (r - want).abs() <= 1.0 {
                "turn_left turns clockwise: the yaw's sign is flipped (yaw grows counter-clockwise, y is to the left)".into()
            } else if drift > 0.05 {
                format!("a turn moved the position by {drift:.2} m: a turn is in place")
            } else {
                format!("a turn changes the yaw by {l:.1}°, not the {want}° the hello declares (degrees vs radians?)")
            }
        },
    )
}

fn forward(facts: &Facts, p: &Probe) -> Check {
    let want = facts.forward_step_m;
    let all = deltas(p, Action::MoveForward);
    // A step into an obstacle moves less, or not at all, or slides along it a little off
    // the heading (Habitat and the builtin world slide): the clean steps are those of the
    // declared size straight ahead; a step longer than declared, or a step of about the
    // declared size far off the heading, is never a slide.
    let clean = all.iter().filter(|d| (d.1 - want).abs() <= 0.03 && d.2.to_degrees().abs() <= 5.0).count();
    let long = all.iter().map(|d| d.1).fold(0.0, f64::max);
    // A slide along a wall at angle a moves want·cos(a); a whole step's length far off the
    // heading is no slide but a pose whose yaw and position disagree.
    let askew: Vec<f64> =
        all.iter().filter(|d| (d.1 - want).abs() <= 0.01 && d.2.to_degrees().abs() > 20.0).map(|d| d.2.to_degrees()).collect();
    let others = all.len() - clean;
    let ok = clean >= 2 && long <= want + 0.03 && askew.is_empty();
    check(
        "forward",
        ok,
        format!(
            "{clean} of {} steps moved {want} m straight ahead (±3 cm, ±5°); {others} moved less, not at all or slid (an obstacle); the longest moved {long:.3} m",
            all.len()
        ),
        || {
            if let Some(a) = askew.first() {
                if (a.abs() - 180.0).abs() <= 15.0 {
                    "move_forward moves backwards in the reported pose (x is forward)".into()
                } else if (a.abs() - 90.0).abs() <= 15.0 {
                    "move_forward moves sideways in the reported pose: x and y are swapped (x forward at the start, y left)".into()
                } else {
                    format!("move_forward moves {a:.0}° off the reported heading: the pose's yaw and its position disagree (a flipped yaw?)")
                }
            } else if long > want + 0.03 {
                format!("move_forward moves {long:.2} m, not the {want} m the hello declares")
            } else if long >= 0.02 && clean == 0 {
                format!("no move_forward moved the declared {want} m (the longest {long:.2} m)")
            } else {
                format!("only {clean} step(s) moved freely: the probe's start is cramped; try another --episode")
            }
        },
    )
}

fn depth_range(facts: &Facts, p: &Probe) -> Check {
    let c = facts.camera;
    let (mut inside, mut total) = (0usize, 0usize);
    let mut all = Vec::new();
    for s in &p.seen {
        for &d in &s.obs.frame.depth {
            let d = d as f64;
            total += 1;
            inside += (d == 0.0 || (d >= c.min_depth - 1e-3 && d <= c.max_depth + 1e-3)) as usize;
            all.push(d);
        }
    }
    let share = inside as f64 / total.max(1) as f64;
    let med = median(&mut all).unwrap_or(0.0);
    check(
        "depth range",
        share >= 0.995,
        format!(
            "{:.1} % of depth values within the declared {}–{} m (or 0, a hole); median {med:.2}",
            100.0 * share,
            c.min_depth,
            c.max_depth
        ),
        || {
            if med > 50.0 * c.max_depth.max(1.0) {
                format!("depth looks like millimetres (median {med:.0}), declared as metres: divide by 1000")
            } else {
                "depth values lie outside the declared range: clip to [min_depth, max_depth] as Habitat's sensor does, or declare the range"
                    .into()
            }
        },
    )
}

/// Heights above the floor of the floor pixels, by column band: the semantic image's floor
/// when the env sends one, else the lowest quarter of the rows where the depth returns.
fn floor_heights(facts: &Facts, p: &Probe) -> [Vec<f64>; 5] {
    let c = facts.camera;
    let (f, cy) = (c.focal(), c.cy());
    let mut bands: [Vec<f64>; 5] = Default::default();
    for s in &p.seen {
        let fr = &s.obs.frame;
        let (w, h) = (fr.width as usize, fr.height as usize);
        if (w, h) != (c.width as usize, c.height as usize) {
            continue;
        }
        for v in 0..h {
            let up = (cy - (v as f64 + 0.5)) / f;
            if up >= 0.0 {
                continue;
            }
            for u in 0..w {
                let d = fr.depth[v * w + u] as f64;
                let floor = match &fr.semantic {
                    Some(sem) => matches!(Semantic::decode(sem[v * w + u]), Semantic::Floor { .. }),
                    None => v * 4 >= h * 3 && d > c.min_depth && d < 0.98 * c.max_depth,
                };
                if floor && d > 0.0 && d < 0.98 * c.max_depth {
                    bands[(u * 5 / w).min(4)].push(c.height_m + up * d);
                }
            }
        }
    }
    bands
}

/// The median floor height of each column band (None: no floor seen there).
fn floor_medians(facts: &Facts, p: &Probe) -> [Option<f64>; 5] {
    floor_heights(facts, p).map(|mut b| median(&mut b))
}

fn floor(med: &[Option<f64>; 5]) -> Check {
    let centre = med[2].unwrap_or(0.0);
    let shown: Vec<String> =
        BANDS.iter().zip(med).map(|(n, m)| format!("{n} {}", m.map_or("—".into(), |m| format!("{m:+.3} m")))).collect();
    let worst = med.iter().flatten().map(|m| m - centre).fold(0.0f64, |a, b| if b.abs() > a.abs() { b } else { a });
    let edges = [med[0], med[4]].iter().flatten().map(|m| m - centre).sum::<f64>() / 2.0;
    let ok = med.iter().all(|m| m.is_some()) && worst.abs() <= 0.04;
    check("floor across the image", ok, format!("the floor back-projects to {}", shown.join(", ")), || {
        if med.iter().any(|m| m.is_none()) {
            "no floor in some columns of any frame: is the floor rendered?".into()
        } else {
            let way = if edges > 0.0 { "rises" } else { "falls" };
            format!(
                "depth is not z-depth: it varies with the ray's angle, as a distance along the ray does — the floor {way} by {:.2} m at the image edges against the centre (send z-depth: the distance along the camera's axis)",
                edges.abs()
            )
        }
    })
}

fn camera_height(facts: &Facts, med: &[Option<f64>; 5]) -> Check {
    let centre = med[2];
    let h = facts.camera.height_m;
    match centre {
        None => check("camera height", false, "no floor seen in the centre columns".into(), || {
            "no floor to measure the camera's height from".into()
        }),
        Some(m) => check(
            "camera height",
            m.abs() <= 0.05,
            format!("the floor in the centre columns lies at {m:+.3} m: the camera is at {:.3} m, the hello says {h} m", h - m),
            || {
                format!(
                    "the camera is {:.2} m {} than the hello declares — or the declared HFOV is not the one rendered (see the reprojection check)",
                    m.abs(),
                    if m < 0.0 { "higher" } else { "lower" }
                )
            },
        ),
    }
}

/// Of frame `a`'s pixels (every 4th), moved by the pose change into frame `b`: how many
/// land inside `b` with depth and colour that agree.
fn agreement(c: &CameraSpec, a: &Observation, b: &Observation) -> (usize, usize) {
    let (f, cx, cy) = (c.focal(), c.cx(), c.cy());
    let (fa, fb) = (&a.frame, &b.frame);
    let (w, h) = (c.width as usize, c.height as usize);
    if (fa.width as usize, fa.height as usize) != (w, h) || (fb.width as usize, fb.height as usize) != (w, h) {
        return (0, 0);
    }
    let (pa, pb): (Pose2, Pose2) = (a.odometry, b.odometry);
    let (ca, sa, cb, sb) = (cos(pa.yaw), sin(pa.yaw), cos(pb.yaw), sin(pb.yaw));
    let valid = |d: f64| d > c.min_depth + 1e-3 && d < 0.98 * c.max_depth;
    let (mut landed, mut agree) = (0, 0);
    for v in (0..h).step_by(4) {
        for u in (0..w).step_by(4) {
            let d = fa.depth[v * w + u] as f64;
            if !valid(d) {
                continue;
            }
            let (left, up) = ((cx - (u as f64 + 0.5)) / f * d, (cy - (v as f64 + 0.5)) / f * d);
            let (x, y) = (pa.x + d * ca - left * sa, pa.y + d * sa + left * ca);
            let (dx, dy) = (x - pb.x, y - pb.y);
            let (fwd, lat) = (dx * cb + dy * sb, -dx * sb + dy * cb);
            if fwd <= 0.1 {
                continue;
            }
            let (u2, v2) = (cx - lat / fwd * f - 0.5, cy - up / fwd * f - 0.5);
            let (ui, vi) = (u2.round(), v2.round());
            if ui < 0.0 || vi < 0.0 || ui >= w as f64 || vi >= h as f64 {
                continue;
            }
            let k = vi as usize * w + ui as usize;
            let db = fb.depth[k] as f64;
            if !valid(db) {
                continue;
            }
            landed += 1;
            let colour = (0..3).map(|i| (fa.rgb[3 * (v * w + u) + i] as i32 - fb.rgb[3 * k + i] as i32).abs()).sum::<i32>();
            agree += ((fwd - db).abs() <= 0.05 + 0.05 * db && colour <= 60) as usize;
        }
    }
    (landed, agree)
}

fn reprojection(facts: &Facts, p: &Probe) -> Check {
    let mut by: [(usize, usize); 2] = [(0, 0); 2];
    for w in p.seen.windows(2) {
        let k = match w[1].action {
            Some(Action::TurnLeft | Action::TurnRight) => 0,
            Some(Action::MoveForward) => 1,
            _ => continue,
        };
        let (l, a) = agreement(&facts.camera, &w[0].obs, &w[1].obs);
        by[k] = (by[k].0 + l, by[k].1 + a);
    }
    let pct = |(l, a): (usize, usize)| if l == 0 { None } else { Some(100.0 * a as f64 / l as f64) };
    let (t, m) = (pct(by[0]), pct(by[1]));
    let show = |x: Option<f64>| x.map_or("—".into(), |x| format!("{x:.0} %"));
    let ok = t.is_some_and(|t| t >= 75.0) && m.is_none_or(|m| m >= 75.0);
    check(
        "frames agree with motion",
        ok,
        format!(
            "points seen at one step, moved by the reported pose change, land where the next step sees them: turns {}, forward steps {}",
            show(t),
            show(m)
        ),
        || {
            if t.is_none() {
                "no depth within the declared range to move from one frame to the next (see the depth range check)".into()
            } else if t.is_some_and(|t| t < 75.0) {
                "after a turn the frame does not show what the pose change predicts: a wrong yaw sign, a wrong turn angle in the pose, or an HFOV other than the one rendered".into()
            } else {
                "after a forward step the frame does not show what the pose change predicts: a wrong forward distance in the pose, or swapped axes".into()
            }
        },
    )
}

fn semantics(p: &Probe) -> Check {
    let (mut edges, mut matched) = (0usize, 0usize);
    let mut any = false;
    for s in &p.seen {
        let f = &s.obs.frame;
        let Some(sem) = &f.semantic else { continue };
        any = true;
        let w = f.width as usize;
        // What looks different: the kind, and an object's class (two rooms' floors, or
        // two chairs side by side, may share a colour).
        let looks = |code: u32| {
            let s = Semantic::decode(code);
            let class = match s {
                Semantic::Object { class, .. } => Some(class),
                _ => None,
            };
            (std::mem::discriminant(&s), class)
        };
        for (k, pair) in sem.windows(2).enumerate() {
            if (k + 1) % w == 0 || looks(pair[0]) == looks(pair[1]) {
                continue;
            }
            edges += 1;
            let near = (k.saturating_sub(1)..(k + 3).min(sem.len()))
                .any(|j| j + 1 < sem.len() && (0..3).any(|i| (f.rgb[3 * j + i] as i32 - f.rgb[3 * (j + 1) + i] as i32).abs() > 8));
            matched += near as usize;
        }
    }
    if !any {
        return Check {
            name: "semantics line up with RGB",
            verdict: Verdict::Skipped,
            figures: "the env sends no semantic image".into(),
            cause: None,
        };
    }
    let share = 100.0 * matched as f64 / edges.max(1) as f64;
    check(
        "semantics line up with RGB",
        share >= 80.0,
        format!("{share:.1} % of {edges} semantic boundaries have an RGB edge within a pixel"),
        || "the semantic image's boundaries are not where the RGB's are: flipped, shifted or of another camera".into(),
    )
}

fn measures(facts: &Facts, p: &Probe) -> Check {
    let Some(m) = p.measures else {
        return check("measures", false, "the env ended the probe's episode before its stop".into(), || {
            "the env ended the episode within the probe's few steps".into()
        });
    };
    let actions = p.seen.len() as u32; // every action after the reset, and the stop
    let mut problems = Vec::new();
    if let Some(why) = m.problem() {
        problems.push(why);
    }
    // distance_to_goal is geodesic to the success region (within the success distance of
    // the target), euclidean_to_goal straight to the target: no path is shorter than the
    // straight line, less the success distance (0.1 m for a map's cells).
    if m.distance_to_goal + facts.success_distance_m + 0.1 < m.euclidean_to_goal {
        problems.push(format!(
            "the geodesic distance to the success region {:.2} m is shorter than the straight line to the target {:.2} m less the success distance {} m",
            m.distance_to_goal, m.euclidean_to_goal, facts.success_distance_m
        ));
    }
    if m.success && m.euclidean_to_goal > facts.success_distance_m + 1e-6 {
        problems.push(format!(
            "success {:.2} m from the goal, beyond the success distance {} m",
            m.euclidean_to_goal, facts.success_distance_m
        ));
    }
    if !m.called_stop {
        problems.push("`called_stop` is false after a stop".into());
    }
    if m.steps != actions {
        problems.push(format!("`steps` is {}, after {actions} actions", m.steps));
    }
    let figures = format!(
        "after the stop: steps {}, geodesic {:.2} m, Euclidean {:.2} m, success {}",
        m.steps, m.distance_to_goal, m.euclidean_to_goal, m.success
    );
    let ok = problems.is_empty();
    check("measures", ok, figures, || problems.join("; "))
}

/// Why an exec env could not be opened for its check.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    #[error(transparent)]
    Exec(#[from] crate::run::exec::ExecError),
    #[error("the env lists no episode `{0}`")]
    NoSuchEpisode(String),
    #[error("the env lists no episode")]
    NoEpisodes,
    #[error(transparent)]
    Open(#[from] crate::run::RunError),
}

/// An exec env to probe: its first episode (or `episode`), and what its hello declares.
pub fn open_exec(
    spec: &crate::run::exec::ExecSpec,
    episode: Option<&str>,
    max_listing_bytes: u64,
) -> Result<(crate::run::exec::ExecEnv, Facts, String), OpenError> {
    use crate::run::set::World;
    let (hello, listed) = crate::run::exec::probe(spec, max_listing_bytes)?;
    let set = crate::run::exec::episode_set(&hello, &listed, None)?;
    let chosen = match episode {
        Some(id) => set.episodes.iter().find(|e| e.id == id).ok_or_else(|| OpenError::NoSuchEpisode(id.into()))?,
        None => set.episodes.first().ok_or(OpenError::NoEpisodes)?,
    };
    let cfg = crate::eval::config::RunConfig::new(crate::core::agent::Policy::Fbe, hello.camera, &Default::default(), 0);
    let world = crate::run::exec::ExecWorld::new(spec.clone(), false);
    let (env, _) = world.open(&cfg, chosen)?;
    let facts = Facts {
        camera: hello.camera,
        forward_step_m: hello.forward_step_m,
        turn_deg: hello.turn_deg,
        success_distance_m: hello.success_distance_m,
    };
    Ok((env, facts, chosen.id.clone()))
}

/// The builtin world's episode `spec` to probe, without odometry noise, and its facts.
pub fn open_builtin(spec: &crate::eval::episodes::EpisodeSpec, camera: CameraSpec) -> (crate::sim::BuiltinEnv, Facts) {
    let mut cfg = crate::eval::config::RunConfig::new(crate::core::agent::Policy::Fbe, camera, &Default::default(), 0);
    cfg.odometry_noise = Default::default();
    let (env, _) = crate::run::builtin_world::builtin_env(&cfg, spec);
    let facts = Facts {
        camera,
        forward_step_m: crate::task::FORWARD_STEP_M,
        turn_deg: crate::task::TURN_DEG,
        success_distance_m: crate::sim::scene::SUCCESS_RADIUS,
    };
    (env, facts)
}

/// The report as text: one line per check, its figures, the likely cause of a failure.
pub fn report(what: &str, checks: &[Check]) -> String {
    use std::fmt::Write;
    let mut out = format!("env check: {what}\n");
    for c in checks {
        let v = match c.verdict {
            Verdict::Pass => "PASS",
            Verdict::Fail => "FAIL",
            Verdict::Skipped => "skip",
        };
        let _ = writeln!(out, "  {v}  {:<26} {}", c.name, c.figures);
        if let Some(cause) = &c.cause {
            let _ = writeln!(out, "        {:<26} likely cause: {cause}", "");
        }
    }
    let failed = checks.iter().filter(|c| c.verdict == Verdict::Fail).count();
    let _ = match failed {
        0 => writeln!(out, "verdict: every check holds ({} checks)", checks.len()),
        n => writeln!(out, "verdict: {n} of {} checks failed", checks.len()),
    };
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::oracle::frame::Frame;
    use std::sync::Arc;

    /// The builtin world with one planted mistake, as a bridge might make it.
    #[derive(Clone, Copy, PartialEq)]
    enum Bug {
        None,
        RayDepth,
        YawFlip,
        DoubleStep,
        DepthMillimetres,
    }

    struct Planted {
        env: crate::sim::BuiltinEnv,
        bug: Bug,
        cam: CameraSpec,
    }

    impl Planted {
        fn spoil(&self, mut o: Observation) -> Observation {
            match self.bug {
                Bug::None => {}
                Bug::YawFlip => o.odometry.yaw = -o.odometry.yaw,
                Bug::DoubleStep => (o.odometry.x, o.odometry.y) = (2.0 * o.odometry.x, 2.0 * o.odometry.y),
                Bug::RayDepth | Bug::DepthMillimetres => {
                    let f: &Frame = &o.frame;
                    let mut g = f.clone();
                    let (w, fl, cx) = (g.width as usize, self.cam.focal(), self.cam.cx());
                    for (k, d) in g.depth.iter_mut().enumerate() {
                        *d = match self.bug {
                            // Distance along the ray: z / cos of the column's angle.
                            Bug::RayDepth => {
                                let a = ((cx - (k % w) as f64 - 0.5) / fl).atan();
                                (*d as f64 / a.cos()).min(self.cam.max_depth) as f32
                            }
                            _ => *d * 1000.0,
                        };
                    }
                    o.frame = Arc::new(Frame::new(g.width, g.height, g.rgb, g.depth, g.semantic));
                }
            }
            o
        }
    }

    impl Env for Planted {
        fn camera(&self) -> CameraSpec {
            self.env.camera()
        }
        fn reset(&mut self) -> Result<Observation, EnvError> {
            let o = self.env.reset()?;
            Ok(self.spoil(o))
        }
        fn step(&mut self, a: Action) -> Result<Observation, EnvError> {
            let o = self.env.step(a)?;
            Ok(self.spoil(o))
        }
        fn measures(&self) -> EpisodeMeasures {
            self.env.measures()
        }
        fn true_pose(&self) -> Pose2 {
            self.env.true_pose()
        }
    }

    fn failed(bug: Bug, declare: impl Fn(&mut Facts)) -> Vec<(&'static str, String)> {
        let set = crate::eval::episodes::generate(1, 7);
        let cam = CameraSpec::with_resolution(96, 72);
        let (env, mut facts) = open_builtin(&set.episodes[0], cam);
        let mut env = Planted { env, bug, cam };
        let p = probe(&mut env, &facts).unwrap();
        declare(&mut facts);
        analyse(&facts, &p).into_iter().filter(|c| c.verdict == Verdict::Fail).map(|c| (c.name, c.cause.unwrap_or_default())).collect()
    }

    #[test]
    fn the_builtin_world_passes_every_check() {
        assert_eq!(failed(Bug::None, |_| {}), vec![]);
    }

    #[test]
    fn each_planted_mistake_fails_the_check_that_names_it() {
        let names = |v: &[(&'static str, String)]| v.iter().map(|x| x.0).collect::<Vec<&'static str>>();
        let ray = failed(Bug::RayDepth, |_| {});
        assert_eq!(names(&ray)[0], "floor across the image", "{ray:?}");
        assert!(ray[0].1.contains("depth is not z-depth") && ray[0].1.contains("falls"), "{ray:?}");
        let yaw = failed(Bug::YawFlip, |_| {});
        assert!(names(&yaw).contains(&"turns") && yaw[0].1.contains("the yaw's sign is flipped"), "{yaw:?}");
        assert!(names(&yaw).contains(&"frames agree with motion"), "{yaw:?}");
        let step = failed(Bug::DoubleStep, |_| {});
        assert!(names(&step).contains(&"forward") && step.iter().any(|c| c.1.contains("moves 0.50 m")), "{step:?}");
        let mm = failed(Bug::DepthMillimetres, |_| {});
        assert!(mm.iter().any(|c| c.0 == "depth range" && c.1.contains("millimetres")), "{mm:?}");
        let hfov = failed(Bug::None, |f| f.camera.hfov_deg = 90.0);
        assert!(names(&hfov).contains(&"camera height") && names(&hfov).contains(&"frames agree with motion"), "{hfov:?}");
        let height = failed(Bug::None, |f| f.camera.height_m += 0.3);
        assert_eq!(names(&height), ["camera height"], "{height:?}");
        assert!(height[0].1.contains("0.30 m lower"), "{height:?}");
        let turn = failed(Bug::None, |f| f.turn_deg = 45.0);
        assert!(names(&turn).contains(&"turns"), "{turn:?}");
    }
}
