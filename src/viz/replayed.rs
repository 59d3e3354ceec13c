//! Pictures of a recorded episode, drawn from its trace by replaying it (no model, no
//! simulator re-run): a live-VLM recording draws as well as a simulated one. The house
//! underneath is the builtin world's (rebuilt from the episode's seed) when the trace was
//! recorded there; a trace of another world draws the agent's own map alone.
//!
//! A trace holds the odometry, not the true pose, so the path drawn is the odometry
//! composed with the episode's start (the true path when odometry is noise-free, as in
//! the default builtin configuration).

use crate::core::agent::StepRecord;
use crate::eval::results::EpisodeResult;
use crate::math::Pose2;
use crate::oracle::frame::Frame;
use crate::run::replay::replay_trace_observed;
use crate::run::{Artifacts, Trace};
use crate::viz::animate::{Gif, Layout};
use crate::viz::episode::{base, draw_episode, outcome_lines, wrap};
use crate::viz::VizError;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// What to draw.
#[derive(Debug, Clone, Copy)]
pub struct RenderOptions {
    /// Also an animated GIF.
    pub animate: bool,
    /// Every `stride`-th step becomes a frame (and the last step).
    pub stride: u32,
    /// Hundredths of a second per frame.
    pub delay_cs: u16,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions { animate: false, stride: 4, delay_cs: 12 }
    }
}

/// What was written for one trace.
#[derive(Debug, Clone)]
pub struct Rendered {
    pub picture: PathBuf,
    pub animation: Option<PathBuf>,
    pub frames: usize,
    pub result: EpisodeResult,
    /// Whether every text of the picture and of every frame stayed inside it.
    pub text_inside: bool,
}

/// The animation's map scale (pixels per metre): the still picture's is 50.
const ANIMATION_SCALE: f64 = 30.0;

/// Replays `trace` and writes `<id>.<policy>.png` (and `.gif`) into `dir`.
pub fn render_trace(trace: &Trace, dir: &Path, opts: &RenderOptions) -> Result<Rendered, VizError> {
    let spec = &trace.header.episode;
    let cfg = &trace.header.config;
    let scene = cfg.is_builtin().then(|| Arc::new(spec.scene()));
    let start = if scene.is_some() { spec.start } else { Pose2::default() };
    let world = |odo: &Pose2| start.compose(odo);
    // Pass 1: the path and the episode's end (the still picture; bounds for the animation).
    let mut path = vec![start];
    let mut last: Option<StepRecord> = None;
    let (outcome, agent) = replay_trace_observed(trace, None, &mut |rec, view| {
        path.push(world(&view.observation.odometry));
        last = Some(rec.clone());
    })?;
    if let Some(d) = &outcome.divergence {
        return Err(VizError::Diverged {
            trace: trace.path.clone(),
            step: d.step,
            kind: d.kind.to_string(),
            then: ": pictures are drawn from a replay that reproduces the recording",
        });
    }
    // The recording's own result when the footer has one: it carries what only the
    // recording saw (the semantics behind `taken_for`; a replay's frames have none).
    let recorded = trace.footer.as_ref().and_then(|f| f.result.clone());
    let (agent, result) = match (agent, recorded.or(outcome.result)) {
        (Some(a), Some(r)) => (a, r),
        _ => return Err(VizError::NoResult { trace: trace.path.clone() }),
    };
    let top_down = trace.footer.as_ref().and_then(|f| f.top_down.clone()).map(std::sync::Arc::new);
    let art = Artifacts { true_path: path.clone(), agent, scene: scene.clone(), start, last, path_is_odometry: true, top_down };
    let stem = crate::run::set::trace_file_name(&spec.id, cfg.agent.policy);
    let stem = stem.trim_end_matches(".mcap");
    let picture = dir.join(format!("{stem}.png"));
    let still = draw_episode(spec, &result, &art)?;
    still.save_png(&picture)?;
    let mut rendered = Rendered { picture, animation: None, frames: 0, result: result.clone(), text_inside: !still.clipped_text };
    let mut clipped = false;
    if !opts.animate {
        return Ok(rendered);
    }
    // Pass 2: a frame every `stride` steps, on a base sized by what pass 1 saw.
    let (base_canvas, layer, map_w) = base(scene.as_deref(), art.top_down.as_deref(), &art.agent, start, ANIMATION_SCALE, &path);
    let mut base_canvas = base_canvas;
    if let Some(s) = &scene {
        crate::viz::episode::room_labels(&mut base_canvas, &s.house, &layer.view, map_w);
    }
    let layout = Layout::new(base_canvas, layer, map_w, scene.is_some(), cfg.camera.width, cfg.camera.height);
    let gif_path = dir.join(format!("{stem}.gif"));
    let mut gif = Gif::create(&gif_path, layout.w, layout.h)?;
    let chars = layout.w / 8 - 2;
    let stride = opts.stride.max(1);
    let total = result.steps;
    let mut so_far: Vec<(f64, f64)> = vec![(start.x, start.y)];
    let mut failure: Option<VizError> = None;
    let mut held: Option<(Arc<Frame>, StepRecord)> = None;
    // The last frame's second line: the outcome, its cause, what a wrong stop took.
    let outcome_line = outcome_lines(spec, &result).iter().skip(2).map(|(_, l)| l.clone()).collect::<Vec<_>>().join("; ");
    let (_, end_agent) = replay_trace_observed(trace, None, &mut |rec, view| {
        let p = world(&view.observation.odometry);
        so_far.push((p.x, p.y));
        let is_last = rec.step + 1 >= total || rec.action == crate::task::Action::Stop;
        if failure.is_some() || !(rec.step % stride == 0 || is_last) {
            held = Some((view.observation.frame.clone(), rec.clone()));
            return;
        }
        let mut caption = vec![format!(
            "step {} of {}   action {}   phase {:?}   {} VLM queries this step",
            rec.step,
            total,
            rec.action.as_str(),
            rec.phase,
            rec.vlm.len()
        )];
        if is_last {
            caption.push(outcome_line.clone());
        }
        let caption: Vec<String> = caption.iter().flat_map(|l| wrap(l, chars)).collect();
        let frame = layout.frame(&view.observation.frame, rec, view.agent, &so_far, &caption);
        clipped |= frame.clipped_text;
        if let Err(e) = gif.push(&frame, if is_last { opts.delay_cs.saturating_mul(20) } else { opts.delay_cs }) {
            failure = Some(e);
        }
        held = None;
    })?;
    if let Some(e) = failure {
        return Err(e);
    }
    // A last step that was not a frame (the replay's final step fell between strides).
    if let (Some((frame, rec)), Some(agent)) = (held, end_agent) {
        let caption = wrap(&outcome_line, chars);
        let f = layout.frame(&frame, &rec, &agent, &so_far, &caption);
        clipped |= f.clipped_text;
        gif.push(&f, opts.delay_cs.saturating_mul(20))?;
    }
    rendered.text_inside &= !clipped;
    rendered.frames = gif.frames;
    rendered.animation = Some(gif_path);
    Ok(rendered)
}
