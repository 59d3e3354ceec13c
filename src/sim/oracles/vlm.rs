//! The **simulated** VLM (`--vlm sim`). Not LLaVA, and never presented as one.
//!
//! It looks only at what a VLM would see: the current frame's pixels and that frame's
//! semantic image (what is visible in it), plus the fixed co-occurrence table
//! [`PRIORS`]. It never reads hidden scene state or geodesic distances. It answers in text,
//! in the paper's template, with seeded noise and a configurable rate of realistic
//! malformed replies (prose around the scores, percentages, a missing line, an echoed
//! `[Score]`, markdown, a reasoning draft before the final answer, a 0–10 scale, a refusal),
//! so the reply parser is exercised on every run.
//!
//! Scoring: the image is cut into left, centre and right thirds. A third's evidence is the
//! strongest `prior(target, thing) × salience(fraction of the third it covers)` over what
//! it shows (objects, the room type of floors and walls, door frames); the target itself
//! has prior 1. `go forward` follows the centre (and, weaker, the sides), `turn left/right`
//! their thirds, `go backward` rises when the view ahead is closed and nothing relevant is
//! seen. When the prompt carries history (the structured `history` of the request) it
//! follows the prompt's instructions: after alternating turns it favours going forward, and
//! it lowers a turn repeated many times — what the paper asks of LLaVA.
//!
//! Determinism: the noise stream is seeded from the run seed and the request (pixel hash,
//! prompt, task), so the same request always gets the same reply.

use crate::math::normal;
use crate::oracle::vlm::{Vlm, VlmError, VlmReply, VlmRequest, VlmTask};
use crate::sim::category::{ObjectClass, RoomType, Semantic};
use crate::task::{Action, Category};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

pub const SIM_VLM_MODEL: &str = "histnav-simulated-vlm/1";

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SimVlmConfig {
    /// Fraction of replies that deviate from the template.
    pub malformed_rate: f64,
    /// Standard deviation of the score noise.
    pub noise: f64,
    /// Probability of a wrong verification answer.
    pub verify_error: f64,
    pub seed: u64,
}

impl Default for SimVlmConfig {
    fn default() -> Self {
        SimVlmConfig { malformed_rate: 0.15, noise: 0.07, verify_error: 0.05, seed: 0 }
    }
}

/// What a scene element says about where a target is likely to be.
#[derive(Debug, Clone, Copy)]
pub enum Thing {
    Object(ObjectClass),
    Room(RoomType),
    DoorFrame,
}

/// The documented co-occurrence priors: (target, thing, prior in [0, 1]).
pub const PRIORS: &[(Category, Thing, f64)] = {
    use Category as C;
    use ObjectClass as O;
    use RoomType as R;
    use Thing::*;
    &[
        (C::Chair, Object(O::Table), 0.75),
        (C::Chair, Object(O::Desk), 0.75),
        (C::Chair, Room(R::DiningRoom), 0.7),
        (C::Chair, Room(R::Kitchen), 0.6),
        (C::Chair, Room(R::Office), 0.7),
        (C::Chair, Room(R::LivingRoom), 0.35),
        (C::Chair, Object(O::Counter), 0.4),
        (C::Bed, Room(R::Bedroom), 0.9),
        (C::Bed, Object(O::Wardrobe), 0.7),
        (C::Plant, Room(R::LivingRoom), 0.45),
        (C::Plant, Room(R::Office), 0.4),
        (C::Plant, Room(R::DiningRoom), 0.4),
        (C::Plant, Room(R::Hallway), 0.3),
        (C::Plant, Room(R::Bedroom), 0.3),
        (C::Plant, Object(O::Sofa), 0.35),
        (C::Toilet, Room(R::Bathroom), 0.95),
        (C::Toilet, Object(O::Sink), 0.7),
        (C::Toilet, Object(O::Bathtub), 0.8),
        (C::TvMonitor, Room(R::LivingRoom), 0.7),
        (C::TvMonitor, Object(O::Sofa), 0.75),
        (C::TvMonitor, Room(R::Bedroom), 0.25),
        (C::Sofa, Room(R::LivingRoom), 0.85),
        (C::Sofa, Object(O::TvMonitor), 0.75),
        (C::Sofa, Object(O::Table), 0.3),
    ]
};

/// Door frames and corridors lead somewhere: a weak prior for every target.
const EXIT_PRIOR: f64 = 0.35;

pub fn prior(target: Category, sem: Semantic) -> f64 {
    let base = match sem {
        Semantic::Object { class, .. } if class == ObjectClass::of(target) => return 1.0,
        Semantic::DoorFrame => EXIT_PRIOR,
        Semantic::Floor { room: RoomType::Hallway } | Semantic::Wall { room: RoomType::Hallway } => 0.3,
        _ => 0.0,
    };
    PRIORS
        .iter()
        .filter(|(t, _, _)| *t == target)
        .filter(|(_, th, _)| match (th, sem) {
            (Thing::Object(c), Semantic::Object { class, .. }) => *c == class,
            (Thing::Room(r), Semantic::Floor { room } | Semantic::Wall { room }) => *r == room,
            (Thing::DoorFrame, Semantic::DoorFrame) => true,
            _ => false,
        })
        .map(|(_, _, p)| *p)
        .fold(base, f64::max)
}

pub struct SimulatedVlm {
    pub cfg: SimVlmConfig,
}

impl SimulatedVlm {
    pub fn new(cfg: SimVlmConfig) -> Self {
        SimulatedVlm { cfg }
    }

    fn rng_for(&self, req: &VlmRequest) -> ChaCha8Rng {
        use sha2::Digest;
        let mut h = sha2::Sha256::new();
        h.update(self.cfg.seed.to_le_bytes());
        h.update(req.image.rgb_sha256());
        h.update(req.prompt.as_bytes());
        h.update(serde_json::to_vec(&req.task).unwrap_or_default());
        ChaCha8Rng::from_seed(h.finalize().into())
    }
}

/// Evidence of the left, centre and right thirds for a target.
fn evidence(sem: &[u32], w: usize, h: usize, target: Category) -> [f64; 3] {
    let mut out = [0.0; 3];
    // Per third: pixel counts per distinct semantic value (small sorted vec, no hashing).
    for (t, slot) in out.iter_mut().enumerate() {
        let (u0, u1) = (t * w / 3, (t + 1) * w / 3);
        let mut counts: Vec<(u32, u32)> = Vec::new();
        for v in 0..h {
            for u in u0..u1 {
                let code = sem[v * w + u];
                // Instances of one class count together.
                let key = if code >> 24 == 1 { code & 0xffff_0000 } else { code };
                match counts.binary_search_by_key(&key, |c| c.0) {
                    Ok(i) => counts[i].1 += 1,
                    Err(i) => counts.insert(i, (key, 1)),
                }
            }
        }
        let total = ((u1 - u0) * h).max(1) as f64;
        for (code, n) in counts {
            let s = Semantic::decode(code);
            let p = prior(target, s);
            if p <= 0.0 {
                continue;
            }
            let frac = n as f64 / total;
            // The target itself is salient when small; context needs more of the view.
            let full = if p >= 1.0 { 0.01 } else { 0.06 };
            let salience = (frac / full).min(1.0).sqrt();
            *slot = f64::max(*slot, p * salience);
        }
    }
    out
}

/// True when the target class makes up at least 30 % of the object pixels in the box.
fn box_shows(sem: &[u32], w: usize, h: usize, class: ObjectClass, b: [f32; 4]) -> bool {
    let (u0, v0) = (b[0].max(0.0) as usize, b[1].max(0.0) as usize);
    let (u1, v1) = ((b[2].max(0.0) as usize).min(w.saturating_sub(1)), (b[3].max(0.0) as usize).min(h.saturating_sub(1)));
    let (mut hit, mut objects) = (0usize, 0usize);
    for v in v0..=v1.max(v0).min(h.saturating_sub(1)) {
        for u in u0..=u1.max(u0).min(w.saturating_sub(1)) {
            if let Semantic::Object { class: c, .. } = Semantic::decode(sem[v * w + u]) {
                objects += 1;
                if c == class {
                    hit += 1;
                }
            }
        }
    }
    hit >= 4 && hit * 10 >= objects * 3
}

fn alternating_turns(h: &[Action]) -> bool {
    h.len() >= 4 && h[h.len() - 4..].windows(2).all(|p| p[0].is_turn() && p[1].is_turn() && p[0] != p[1])
}

impl Vlm for SimulatedVlm {
    fn model(&self) -> &str {
        SIM_VLM_MODEL
    }
    fn is_simulated(&self) -> bool {
        true
    }

    fn query(&mut self, req: &VlmRequest) -> Result<VlmReply, VlmError> {
        let frame = &req.image;
        let sem = frame.semantic.as_ref().ok_or(VlmError::NoSemantics)?;
        let (w, h) = (frame.width as usize, frame.height as usize);
        let mut rng = self.rng_for(req);
        let text = match &req.task {
            VlmTask::Verify { target, bbox } => {
                let truth = box_shows(sem, w, h, ObjectClass::of(*target), *bbox);
                let answer = if rng.random::<f64>() < self.cfg.verify_error { !truth } else { truth };
                verify_text(answer, *target, &mut rng, self.cfg.malformed_rate)
            }
            VlmTask::ActionScores { target, history } => {
                let [l, c, r] = evidence(sem, w, h, *target);
                // Openness ahead: share of the central column band farther than 2 m.
                let (u0, u1) = (w / 3, 2 * w / 3);
                let mut open = 0usize;
                let mut tot = 0usize;
                for v in 0..h {
                    for u in u0..u1 {
                        tot += 1;
                        if frame.depth[v * w + u] >= 2.0 {
                            open += 1;
                        }
                    }
                }
                let openness = open as f64 / tot.max(1) as f64;
                let mut fwd = 0.15 + 0.8 * c.max(0.7 * l.max(r)) + 0.1 * openness;
                let mut left = 0.1 + 0.8 * l;
                let mut right = 0.1 + 0.8 * r;
                let back = 0.1 + 0.4 * (1.0 - openness) + if l.max(c).max(r) < 0.3 { 0.15 } else { 0.0 };
                if !history.is_empty() {
                    if alternating_turns(history) {
                        fwd += 0.25;
                        left -= 0.2;
                        right -= 0.2;
                    }
                    let recent = &history[history.len().saturating_sub(6)..];
                    if recent.iter().filter(|&&a| a == Action::TurnLeft).count() >= 5 {
                        left -= 0.15;
                    }
                    if recent.iter().filter(|&&a| a == Action::TurnRight).count() >= 5 {
                        right -= 0.15;
                    }
                }
                let mut noisy = |v: f64| ((v + self.cfg.noise * normal(&mut rng)).clamp(0.0, 1.0) * 100.0).round() / 100.0;
                let s = [noisy(fwd), noisy(back), noisy(right), noisy(left)];
                scores_text(s, &mut rng, self.cfg.malformed_rate, *target)
            }
        };
        Ok(VlmReply { text })
    }
}

const LABELS: [&str; 4] = ["Go forward", "Go backward", "Turn right", "Turn left"];

fn template(s: [f64; 4]) -> String {
    (0..4).map(|k| format!("- {}: {:.2}", LABELS[k], s[k])).collect::<Vec<_>>().join("\n")
}

/// A reply in the template, or (at the configured rate) one of the ways LLaVA deviates.
fn scores_text(s: [f64; 4], rng: &mut ChaCha8Rng, malformed_rate: f64, target: Category) -> String {
    if rng.random::<f64>() >= malformed_rate {
        return template(s);
    }
    let name = target.prompt_name();
    match rng.random_range(0..9) {
        0 => format!("Looking at the image, I can see part of a room. To find the {name}, here are my scores:\n{}\nI hope this helps the robot!", template(s)),
        1 => (0..4).map(|k| format!("- {}: {}%", LABELS[k], (s[k] * 100.0).round() as i64)).collect::<Vec<_>>().join("\n"),
        2 => {
            let drop = rng.random_range(0..4);
            (0..4).filter(|&k| k != drop).map(|k| format!("- {}: {:.2}", LABELS[k], s[k])).collect::<Vec<_>>().join("\n")
        }
        3 => "- Go forward: [Score]\n- Go backward: [Score]\n- Turn right: [Score]\n- Turn left: [Score]".to_string(),
        4 => (0..4).map(|k| format!("**{}**: {:.2}", LABELS[k], s[k])).collect::<Vec<_>>().join("\n"),
        5 => format!(
            "Let me think. At first glance go forward: {:.1} and turn left: {:.1} seem reasonable, but the history matters.\nFinal answer:\n{}",
            1.0 - s[0],
            1.0 - s[3],
            template(s)
        ),
        6 => format!("go_forward = {:.2}, go_backward = {:.2}, turn_right = {:.2}, turn_left = {:.2}", s[0], s[1], s[2], s[3]),
        7 => format!("I'm sorry, but I cannot determine from this image which direction leads to the {name}."),
        _ => (0..4).map(|k| format!("{}: {}/10", LABELS[k], (s[k] * 10.0).round() as i64)).collect::<Vec<_>>().join("\n"),
    }
}

fn verify_text(answer: bool, target: Category, rng: &mut ChaCha8Rng, malformed_rate: f64) -> String {
    let name = target.prompt_name();
    if rng.random::<f64>() >= malformed_rate {
        return if answer { format!("Yes, the detected object is a {name}.") } else { format!("No, the detected object is not a {name}.") };
    }
    match rng.random_range(0..3) {
        0 => {
            if answer {
                "**Yes**".into()
            } else {
                "**No**".into()
            }
        }
        1 => {
            if answer {
                format!("Looking closely at the image, I think so. Yes, it looks like a {name}.")
            } else {
                format!("Looking closely, this is something else. No.")
            }
        }
        _ => "It is hard to tell from this viewpoint.".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::oracle::env::Frame;
    use crate::oracle::vlm::parse::{parse_scores, ParseStatus};
    use crate::oracle::vlm::SamplingParams;
    use std::sync::Arc;

    fn frame_with(left: Semantic, centre: Semantic, right: Semantic) -> Arc<Frame> {
        let (w, h) = (30, 12);
        let mut f = Frame::blank(w, h);
        let sem = f.semantic.as_mut().unwrap();
        for v in 0..h as usize {
            for u in 0..w as usize {
                sem[v * w as usize + u] = match u * 3 / w as usize {
                    0 => left.encode(),
                    1 => centre.encode(),
                    _ => right.encode(),
                };
            }
        }
        f.depth.iter_mut().for_each(|d| *d = 3.0);
        Arc::new(f)
    }

    fn ask(f: Arc<Frame>, target: Category, history: Vec<Action>, malformed: f64) -> String {
        ask_with(f, target, history, malformed, "p")
    }

    fn ask_with(f: Arc<Frame>, target: Category, history: Vec<Action>, malformed: f64, prompt: &str) -> String {
        let mut vlm = SimulatedVlm::new(SimVlmConfig { malformed_rate: malformed, noise: 0.0, ..Default::default() });
        let req = VlmRequest {
            model: SIM_VLM_MODEL.into(),
            task: VlmTask::ActionScores { target, history },
            prompt: prompt.into(),
            template_sha256: "t".into(),
            image: f,
            params: SamplingParams::default(),
        };
        vlm.query(&req).unwrap().text
    }

    #[test]
    fn scores_follow_what_is_visible() {
        let bath = Semantic::Floor { room: RoomType::Bathroom };
        let hall = Semantic::Wall { room: RoomType::Hallway };
        let kitchen = Semantic::Floor { room: RoomType::Kitchen };
        let p = parse_scores(&ask(frame_with(bath, hall, kitchen), Category::Toilet, vec![], 0.0));
        assert_eq!(p.status, ParseStatus::Ok);
        let s = p.scores;
        assert!(s.turn_left.unwrap() > s.turn_right.unwrap() + 0.5, "{s:?}");
    }

    #[test]
    fn history_of_alternating_turns_pushes_forward() {
        let hall = Semantic::Wall { room: RoomType::Hallway };
        let f = frame_with(hall, hall, hall);
        use Action::*;
        let a = parse_scores(&ask(f.clone(), Category::Bed, vec![], 0.0)).scores;
        let b = parse_scores(&ask(f, Category::Bed, vec![TurnLeft, TurnRight, TurnLeft, TurnRight], 0.0)).scores;
        assert!(b.go_forward.unwrap() > a.go_forward.unwrap() + 0.2);
    }

    #[test]
    fn malformed_replies_come_at_the_configured_rate() {
        let hall = Semantic::Wall { room: RoomType::Hallway };
        let f = frame_with(hall, hall, hall);
        let text = ask(f.clone(), Category::Bed, vec![], 1.0);
        assert_ne!(text, template([0.0; 4]));
        // Always a reply, never an error, and the parser takes it.
        let _ = parse_scores(&text);
        // The rate, measured: over 2000 requests (the noise stream is seeded per request,
        // so each prompt draws afresh) the share of replies that are not the well-formed
        // one is 0.15 ± 0.03 (σ ≈ 0.008), and exactly 0 at rate 0.
        let share = |rate: f64| {
            let n = 2000;
            let off = (0..n)
                .filter(|i| {
                    let prompt = format!("p{i}");
                    ask_with(f.clone(), Category::Bed, vec![], rate, &prompt) != ask_with(f.clone(), Category::Bed, vec![], 0.0, &prompt)
                })
                .count();
            off as f64 / n as f64
        };
        let at = share(0.15);
        assert!((0.12..=0.18).contains(&at), "measured {at} at rate 0.15");
        assert_eq!(share(0.0), 0.0);
    }
}
