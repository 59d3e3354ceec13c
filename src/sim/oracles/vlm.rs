//! The **simulated** VLM (`--vlm sim`). Not LLaVA, and never presented as one.
//!
//! Information parity (docs/ARCHITECTURE.md): it answers from exactly what a live VLM is
//! sent ([`VlmRequest::wire`]) — the prompt text and the images — plus the world's
//! perception stand-in for exactly those pixels (each image's semantic image, drawn on
//! and cut the same way as its pixels). What it is asked, the target and the action
//! history it reads from the prompt text ([`read_prompt`]); the object to verify from the
//! red box drawn on the image. It never reads a structured field, depth, hidden scene
//! state or geodesic distances.
//!
//! Its common sense is the table [`PRIORS`]: where people expect the six targets, written
//! from everyday experience — and the house generator (`sim::house`) furnishes rooms from
//! the same expectations. Said plainly: the generator puts sofas and TVs only in living
//! rooms, beds only in bedrooms and toilets only in bathrooms, which is where this table's
//! strongest room prior for each points, so for those four targets the prior is wrong
//! only for the generator's out-of-place share (`builtin:N@SEED,misplaced=F`, 15 % by
//! default); chairs and plants are spread over several rooms by both. Results that lean
//! on the priors are measured with that share from 0 to 0.5 in docs/results.md. Its
//! verification mistakes fall on the instances the simulated detector confuses as far as
//! `--perception-correlation` says ([`crate::sim::appearance`]). `skill` (`--vlm-skill`)
//! blends its scores towards uninformative ones (0 = every action 0.5 before noise), so
//! the value map's contribution can be measured as a curve. It answers in text, in the
//! paper's template, with seeded noise and a configurable rate of realistic malformed
//! replies (prose around the scores, percentages, a missing line, an echoed `[Score]`,
//! markdown, a reasoning draft before the final answer, a 0–10 scale, a refusal), so the
//! reply parser is exercised on every run.
//!
//! Scoring: the image is cut into left, centre and right thirds. A third's evidence is the
//! strongest `prior(target, thing) × salience(fraction of the third it covers)` over what
//! it shows (objects, the room type of floors and walls, door frames); the target itself
//! has prior 1. `go forward` follows the centre (and, weaker, the sides) and how open the
//! view ahead looks (floor and door frames in the centre third), `turn left/right` their
//! thirds, `go backward` rises when the view ahead is closed and nothing relevant is seen.
//! When the prompt lists past actions it follows the prompt's instructions: after
//! alternating turns it favours going forward, and it lowers a turn repeated many times —
//! what the paper asks of LLaVA.
//!
//! Determinism: the noise stream is seeded from the run seed and the wire request (the
//! images' pixel hashes and the prompt), so the same request always gets the same reply.

use crate::math::normal;
use crate::oracle::frame::SEMANTIC_MARK;
use crate::oracle::vlm::{Vlm, VlmError, VlmReply, VlmRequest, WireRequest};
use crate::sim::appearance::Appearance;
use crate::sim::category::{ObjectClass, RoomType, Semantic};
use crate::sim::oracles::detector::look_alike;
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
    /// Semantic skill in [0, 1] (`--vlm-skill`): 1 scores from what it sees, 0 gives every
    /// action 0.5 (before noise), in between the blend.
    #[serde(default = "full_skill", skip_serializing_if = "is_full_skill")]
    pub skill: f64,
    /// Set per episode from the run configuration's `perception_correlation`, not
    /// recorded here: the verifier errs on the instances that look like what it is asked
    /// about as often as the correlation says ([`crate::sim::appearance`]).
    #[serde(skip)]
    pub appearance: Appearance,
}

fn full_skill() -> f64 {
    1.0
}

fn is_full_skill(v: &f64) -> bool {
    *v == 1.0
}

impl Default for SimVlmConfig {
    fn default() -> Self {
        SimVlmConfig { malformed_rate: 0.15, noise: 0.07, verify_error: 0.05, seed: 0, skill: 1.0, appearance: Appearance::default() }
    }
}

/// What a scene element says about where a target is likely to be.
#[derive(Debug, Clone, Copy)]
pub enum Thing {
    Object(ObjectClass),
    Room(RoomType),
}

/// The simulated VLM's common sense: (target, thing seen, prior in [0, 1]) — how strongly
/// seeing the thing suggests the target is near. Written as a person would rate the
/// pairs; not read off the house generator, but agreeing with it for sofa, TV, bed and
/// toilet (see the module doc): it rates TVs plausible in bedrooms and offices, where the
/// generator puts one only out of place, and ignores what the generator furnishes rooms
/// with besides (bookshelves, cabinets).
pub const PRIORS: &[(Category, Thing, f64)] = {
    use Category as C;
    use ObjectClass as O;
    use RoomType as R;
    use Thing::*;
    &[
        (C::Chair, Room(R::DiningRoom), 0.75),
        (C::Chair, Room(R::Office), 0.7),
        (C::Chair, Room(R::Kitchen), 0.55),
        (C::Chair, Room(R::LivingRoom), 0.5),
        (C::Chair, Room(R::Bedroom), 0.3),
        (C::Chair, Object(O::Table), 0.7),
        (C::Chair, Object(O::Desk), 0.75),
        (C::Chair, Object(O::Counter), 0.35),
        (C::Bed, Room(R::Bedroom), 0.9),
        (C::Bed, Object(O::Wardrobe), 0.6),
        (C::Bed, Room(R::LivingRoom), 0.1),
        (C::Plant, Room(R::LivingRoom), 0.5),
        (C::Plant, Room(R::Office), 0.4),
        (C::Plant, Room(R::DiningRoom), 0.4),
        (C::Plant, Room(R::Kitchen), 0.35),
        (C::Plant, Room(R::Bedroom), 0.3),
        (C::Plant, Room(R::Bathroom), 0.25),
        (C::Plant, Room(R::Hallway), 0.3),
        (C::Plant, Object(O::Sofa), 0.3),
        (C::Toilet, Room(R::Bathroom), 0.9),
        (C::Toilet, Object(O::Sink), 0.55),
        (C::Toilet, Object(O::Bathtub), 0.75),
        (C::TvMonitor, Room(R::LivingRoom), 0.7),
        (C::TvMonitor, Room(R::Bedroom), 0.4),
        (C::TvMonitor, Room(R::Office), 0.35),
        (C::TvMonitor, Room(R::Kitchen), 0.15),
        (C::TvMonitor, Object(O::Sofa), 0.7),
        (C::TvMonitor, Object(O::Desk), 0.4),
        (C::TvMonitor, Object(O::Bed), 0.3),
        (C::Sofa, Room(R::LivingRoom), 0.85),
        (C::Sofa, Room(R::Office), 0.2),
        (C::Sofa, Room(R::Bedroom), 0.15),
        (C::Sofa, Object(O::TvMonitor), 0.7),
        (C::Sofa, Object(O::Table), 0.3),
    ]
};

/// Door frames lead somewhere: a weak prior for every target; so do corridors.
const EXIT_PRIOR: f64 = 0.35;
const HALLWAY_PRIOR: f64 = 0.3;

pub fn prior(target: Category, sem: Semantic) -> f64 {
    let base = match sem {
        Semantic::Object { class, .. } if class == ObjectClass::of(target) => return 1.0,
        Semantic::DoorFrame => EXIT_PRIOR,
        Semantic::Floor { room: RoomType::Hallway } | Semantic::Wall { room: RoomType::Hallway } => HALLWAY_PRIOR,
        _ => 0.0,
    };
    PRIORS
        .iter()
        .filter(|(t, _, _)| *t == target)
        .filter(|(_, th, _)| match (th, sem) {
            (Thing::Object(c), Semantic::Object { class, .. }) => *c == class,
            (Thing::Room(r), Semantic::Floor { room } | Semantic::Wall { room }) => *r == room,
            _ => false,
        })
        .map(|(_, _, p)| *p)
        .fold(base, f64::max)
}

/// What the simulated VLM reads in a prompt, as a reader of the text would.
#[derive(Debug, Clone, PartialEq)]
pub struct PromptReading {
    pub asks: Asks,
    /// The first target name the text mentions (a category's prompt name, a whole word).
    pub target: Option<Category>,
    /// The past actions the text lists (`move_forward`, `turn_left`, … in their order).
    pub history: Vec<Action>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Asks {
    /// It asks for scores of the four actions (it names "go forward").
    ActionScores,
    /// It asks a yes-or-no question.
    YesNo,
    /// It asks how well VLFM's caption ("seems like there is a … ahead") fits the image.
    Similarity,
    Unknown,
}

fn word_at(text: &str, i: usize, len: usize) -> bool {
    let b = text.as_bytes();
    let before = i == 0 || !b[i - 1].is_ascii_alphanumeric();
    let after = i + len >= b.len() || !(b[i + len].is_ascii_alphanumeric() || b[i + len] == b'_');
    before && after
}

/// Reads a prompt's text: what it asks, the target, the listed past actions.
pub fn read_prompt(prompt: &str) -> PromptReading {
    let lower = prompt.to_ascii_lowercase();
    let asks = if lower.contains("yes or no") {
        Asks::YesNo
    } else if lower.contains("seems like there is a") {
        Asks::Similarity
    } else if lower.contains("go forward") {
        Asks::ActionScores
    } else {
        Asks::Unknown
    };
    let target = Category::ALL
        .into_iter()
        .filter_map(|c| {
            let name = c.prompt_name();
            lower.match_indices(name).find(|(i, _)| word_at(&lower, *i, name.len())).map(|(i, _)| (i, c))
        })
        .min_by_key(|&(i, _)| i)
        .map(|(_, c)| c);
    let mut history: Vec<(usize, Action)> = Vec::new();
    for a in [Action::MoveForward, Action::TurnLeft, Action::TurnRight] {
        let name = a.as_str();
        history.extend(lower.match_indices(name).filter(|(i, _)| word_at(&lower, *i, name.len())).map(|(i, _)| (i, a)));
    }
    history.sort_by_key(|&(i, _)| i);
    PromptReading { asks, target, history: history.into_iter().map(|(_, a)| a).collect() }
}

pub struct SimulatedVlm {
    pub cfg: SimVlmConfig,
}

impl SimulatedVlm {
    pub fn new(cfg: SimVlmConfig) -> Self {
        SimulatedVlm { cfg }
    }

    fn rng_for(&self, req: &WireRequest<'_>) -> ChaCha8Rng {
        use sha2::Digest;
        let mut h = sha2::Sha256::new();
        h.update(self.cfg.seed.to_le_bytes());
        for image in req.images {
            h.update(image.rgb_sha256());
        }
        h.update(req.prompt.as_bytes());
        ChaCha8Rng::from_seed(h.finalize().into())
    }

    /// The answer to what a live VLM would be sent — and to nothing else.
    pub fn answer(&self, req: &WireRequest<'_>) -> Result<VlmReply, VlmError> {
        let image = req.images.first().ok_or(VlmError::NoImage)?;
        let sem = image.semantic.as_ref().ok_or(VlmError::NoSemantics)?;
        let (w, h) = (image.width as usize, image.height as usize);
        let reading = read_prompt(req.prompt);
        let mut rng = self.rng_for(req);
        let text = match (reading.asks, reading.target) {
            (Asks::YesNo, Some(target)) => {
                let marked = marked_region(sem, w, h);
                let truth = marked.shows(ObjectClass::of(target));
                // A wrong "yes" follows how much the object looks like the target, a wrong
                // "no" how much the target looks like its own look-alike; with neither,
                // the draw is fresh noise (code 0 is no instance).
                let looks = marked.dominant.and_then(|code| match Semantic::decode(code) {
                    Semantic::Object { class, .. } => if truth { look_alike(class) } else { Some(target) }.map(|c| (code, c)),
                    _ => None,
                });
                let (code, asked) = looks.unwrap_or((0, target));
                let wrong = self.cfg.appearance.draw(code, asked, &mut rng);
                let answer = if wrong < self.cfg.verify_error { !truth } else { truth };
                verify_text(answer, target, &mut rng, self.cfg.malformed_rate)
            }
            (Asks::ActionScores, Some(target)) => {
                // Each third's pixel counts, once: the evidence of each and the openness
                // of the centre one are read from them.
                let thirds = [0, 1, 2].map(|t| ColumnWindow::count(sem, w, h, t * w / 3, (t + 1) * w / 3));
                let [l, c, r] = thirds.each_ref().map(|third| third.evidence(target));
                let openness = thirds[1].openness();
                let mut fwd = 0.15 + 0.8 * c.max(0.7 * l.max(r)) + 0.1 * openness;
                let mut left = 0.1 + 0.8 * l;
                let mut right = 0.1 + 0.8 * r;
                let back = 0.1 + 0.4 * (1.0 - openness) + if l.max(c).max(r) < 0.3 { 0.15 } else { 0.0 };
                let history = &reading.history;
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
                let skill = self.cfg.skill.clamp(0.0, 1.0);
                let noise = self.cfg.noise;
                let mut noisy = |v: f64| {
                    let v = skill * v + (1.0 - skill) * 0.5;
                    ((v + noise * normal(&mut rng)).clamp(0.0, 1.0) * 100.0).round() / 100.0
                };
                let s = [noisy(fwd), noisy(back), noisy(right), noisy(left)];
                scores_text(s, &mut rng, self.cfg.malformed_rate, target)
            }
            (Asks::Similarity, Some(target)) => {
                // The whole image at once, as an image-text matcher sees it.
                let e = ColumnWindow::count(sem, w, h, 0, w).evidence(target);
                let skill = self.cfg.skill.clamp(0.0, 1.0);
                let v = skill * (0.05 + 0.9 * e) + (1.0 - skill) * 0.5;
                let v = ((v + self.cfg.noise * normal(&mut rng)).clamp(0.0, 1.0) * 100.0).round() / 100.0;
                similarity_text(v, &mut rng, self.cfg.malformed_rate)
            }
            _ => "I'm not sure what you are asking me to look for in this image.".into(),
        };
        Ok(VlmReply { text })
    }
}

/// A window of columns `u0..u1`, as the simulated VLM reads it: its pixel counts per
/// semantic value ([`semantic_counts`]) and its number of pixels.
struct ColumnWindow {
    counts: Vec<(u32, u32)>,
    pixels: usize,
}

impl ColumnWindow {
    fn count(sem: &[u32], w: usize, h: usize, u0: usize, u1: usize) -> ColumnWindow {
        ColumnWindow { counts: semantic_counts(sem, w, h, u0, u1), pixels: u1.saturating_sub(u0) * h }
    }

    /// Evidence of the window for a target.
    fn evidence(&self, target: Category) -> f64 {
        let mut slot = 0.0f64;
        let total = self.pixels.max(1) as f64;
        for &(code, n) in &self.counts {
            let s = Semantic::decode(code);
            let p = prior(target, s);
            if p <= 0.0 {
                continue;
            }
            let frac = n as f64 / total;
            // The target itself is salient when small; context needs more of the view.
            let full = if p >= 1.0 { 0.01 } else { 0.06 };
            let salience = (frac / full).min(1.0).sqrt();
            slot = f64::max(slot, p * salience);
        }
        slot
    }

    /// How open the view ahead looks (the answer reads it on the centre third): the share
    /// of the window that is floor or door frame, saturating at 40 % (facing a wall
    /// closer than ≈ 1.5 m, the camera at 0.88 m sees no floor at all). A floor's or door
    /// frame's code is its own key in the counts (only object codes are merged by class),
    /// so the share is the per-pixel one (test
    /// `openness_of_the_counts_is_the_per_pixel_openness`).
    fn openness(&self) -> f64 {
        let open: u64 = self
            .counts
            .iter()
            .filter(|&&(code, _)| matches!(Semantic::decode(code), Semantic::Floor { .. } | Semantic::DoorFrame))
            .map(|c| u64::from(c.1))
            .sum();
        (open as f64 / self.pixels.max(1) as f64 / 0.4).min(1.0)
    }
}

/// Pixel counts per distinct semantic value of columns `u0..u1` (instances of one class
/// counted together), sorted by value: a small sorted vec, no hashing. A row is mostly
/// runs of one surface, so the row is taken a run of equal codes at a time — the run's
/// length found by comparing codes only — and a run whose key is the previous run's adds
/// to the same entry without a search (the counts are the same integers as a search per
/// pixel: test `run_counts_are_the_searched_counts`).
fn semantic_counts(sem: &[u32], w: usize, h: usize, u0: usize, u1: usize) -> Vec<(u32, u32)> {
    let mut counts: Vec<(u32, u32)> = Vec::new();
    if u1 <= u0 {
        return counts;
    }
    // The entry the previous run went to, by its key.
    let mut last: Option<(u32, usize)> = None;
    for v in 0..h {
        let mut row = &sem[v * w + u0..v * w + u1];
        while let Some(&code) = row.first() {
            // The first code is the run's, so the run goes on at least one code (and
            // the loop ends whatever `run_length` says).
            let run = 1 + run_length(&row[1..], code);
            row = &row[run..];
            let key = if Semantic::is_object_code(code) { code & 0xffff_0000 } else { code };
            let i = match last {
                Some((k, i)) if k == key => i,
                _ => match counts.binary_search_by_key(&key, |c| c.0) {
                    Ok(i) => i,
                    Err(i) => {
                        counts.insert(i, (key, 0));
                        i
                    }
                },
            };
            counts[i].1 += run as u32;
            last = Some((key, i));
        }
    }
    counts
}

/// The length of the run of `code` that `row` starts with —
/// `row.iter().position(|&c| c != code).unwrap_or(row.len())` — sixteen codes at a time:
/// whether a chunk holds another code is an OR of its comparisons, which LLVM compiles to
/// vector compares, and only the chunk that does is searched code by code (a search one
/// code at a time does not vectorise: its exit is early). Test
/// `a_run_length_is_the_position_of_the_first_other_code`.
#[inline]
fn run_length(row: &[u32], code: u32) -> usize {
    const CHUNK: usize = 16;
    let mut chunks = row.chunks_exact(CHUNK);
    let mut n = 0;
    for chunk in &mut chunks {
        if chunk.iter().fold(false, |other, &c| other | (c != code)) {
            return n + chunk.iter().position(|&c| c != code).unwrap_or(CHUNK);
        }
        n += CHUNK;
    }
    let rest = chunks.remainder();
    n + rest.iter().position(|&c| c != code).unwrap_or(rest.len())
}

/// The object pixels of the region an image marks — inside the drawn box, or the whole
/// image when nothing is drawn —, counted per instance (marks excluded).
struct Marked {
    /// (instance code, pixels), sorted by code.
    counts: Vec<(u32, usize)>,
    /// The instance with the most pixels there (ties → the lower code).
    dominant: Option<u32>,
}

impl Marked {
    /// Whether the region shows the class: at least 4 of its pixels and 30 % of the object
    /// pixels there.
    fn shows(&self, class: ObjectClass) -> bool {
        let objects: usize = self.counts.iter().map(|c| c.1).sum();
        let hit: usize = self
            .counts
            .iter()
            .filter(|(code, _)| matches!(Semantic::decode(*code), Semantic::Object { class: c, .. } if c == class))
            .map(|c| c.1)
            .sum();
        hit >= 4 && hit * 10 >= objects * 3
    }
}

fn marked_region(sem: &[u32], w: usize, h: usize) -> Marked {
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0usize, 0usize);
    for v in 0..h {
        for u in 0..w {
            if sem[v * w + u] == SEMANTIC_MARK {
                (x0, y0, x1, y1) = (x0.min(u), y0.min(v), x1.max(u), y1.max(v));
            }
        }
    }
    let (rows, cols) = if x0 == usize::MAX { (0..h, 0..w) } else { (y0..y1 + 1, x0..x1 + 1) };
    let mut counts: Vec<(u32, usize)> = Vec::new();
    for v in rows {
        for u in cols.clone() {
            let code = sem[v * w + u];
            if matches!(Semantic::decode(code), Semantic::Object { .. }) {
                match counts.binary_search_by_key(&code, |c| c.0) {
                    Ok(i) => counts[i].1 += 1,
                    Err(i) => counts.insert(i, (code, 1)),
                }
            }
        }
    }
    let dominant = counts.iter().max_by(|a, b| a.1.cmp(&b.1).then(b.0.cmp(&a.0))).map(|c| c.0);
    Marked { counts, dominant }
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
        self.answer(&req.wire())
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

/// A similarity reply: the number, or (at the malformed rate) prose, a percentage, a 0–10
/// scale or a refusal.
fn similarity_text(v: f64, rng: &mut ChaCha8Rng, malformed_rate: f64) -> String {
    if rng.random::<f64>() >= malformed_rate {
        return format!("{v:.2}");
    }
    match rng.random_range(0..4) {
        0 => format!("The caption fits the image to some degree. Score: {v:.2}"),
        1 => format!("{}%", (v * 100.0).round() as i64),
        2 => format!("{}/10", (v * 10.0).round() as i64),
        _ => "I cannot say how well the caption fits this image.".into(),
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
                "Looking closely, this is something else. No.".to_string()
            }
        }
        _ => "It is hard to tell from this viewpoint.".into(),
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    /// The openness as first written, pixel by pixel over the centre third: what
    /// [`ColumnWindow::openness`] is pinned to.
    fn openness_per_pixel(sem: &[u32], w: usize, h: usize) -> f64 {
        let (u0, u1) = (w / 3, 2 * w / 3);
        let (mut open, mut total) = (0usize, 0usize);
        for v in 0..h {
            for u in u0..u1 {
                total += 1;
                if matches!(Semantic::decode(sem[v * w + u]), Semantic::Floor { .. } | Semantic::DoorFrame) {
                    open += 1;
                }
            }
        }
        (open as f64 / total.max(1) as f64 / 0.4).min(1.0)
    }

    use crate::sim::oracles::detector::tests::image_of_runs;

    /// The counts as they were taken before the run shortcut: a search per pixel.
    fn searched_counts(sem: &[u32], w: usize, h: usize, u0: usize, u1: usize) -> Vec<(u32, u32)> {
        let mut counts: Vec<(u32, u32)> = Vec::new();
        for v in 0..h {
            for u in u0..u1 {
                let code = sem[v * w + u];
                let key = if code >> 24 == 1 { code & 0xffff_0000 } else { code };
                match counts.binary_search_by_key(&key, |c| c.0) {
                    Ok(i) => counts[i].1 += 1,
                    Err(i) => counts.insert(i, (key, 1)),
                }
            }
        }
        counts
    }

    proptest! {
        // Images of a few codes in runs (objects of one class with several instances
        // included), any column window (wider than the run search's chunks): the same
        // counts as a search per pixel.
        #[test]
        fn run_counts_are_the_searched_counts(
            w in 1usize..48,
            h in 1usize..12,
            a in 0usize..48,
            b in 0usize..48,
            runs in proptest::collection::vec((0u32..6, 1usize..20), 1..40),
        ) {
            let palette = [0u32, 0x0100_0001, 0x0100_0002, 0x0103_0001, 0x0200_0000, 0x0300_0007];
            let sem = image_of_runs(w, h, &palette, runs.iter().map(|&(code, len)| (code as usize, len)));
            let (u0, u1) = (a.min(w), b.min(w));
            prop_assert_eq!(super::semantic_counts(&sem, w, h, u0, u1), searched_counts(&sem, w, h, u0, u1));
        }

        // Rows of runs of a few codes, long and short, across the chunks' edges: a run's
        // length, from any start, is where the first other code is.
        #[test]
        fn a_run_length_is_the_position_of_the_first_other_code(
            runs in proptest::collection::vec((0u32..3, 1usize..40), 0..12),
            start in 0usize..200,
        ) {
            let row: Vec<u32> = runs.iter().flat_map(|&(code, len)| std::iter::repeat_n(code, len)).collect();
            let row = &row[start.min(row.len())..];
            for code in 0..3 {
                prop_assert_eq!(super::run_length(row, code), row.iter().position(|&c| c != code).unwrap_or(row.len()));
            }
        }

        // Images of floors of two rooms, door frames, walls and objects in runs: the
        // openness read on the centre third's counts is the per-pixel openness, bit for
        // bit.
        #[test]
        fn openness_of_the_counts_is_the_per_pixel_openness(
            w in 1usize..30,
            h in 1usize..12,
            runs in proptest::collection::vec((0usize..7, 1usize..12), 1..40),
        ) {
            use crate::sim::category::{ObjectClass, RoomType};
            let palette = [
                Semantic::Floor { room: RoomType::Kitchen }.encode(),
                Semantic::Floor { room: RoomType::Hallway }.encode(),
                Semantic::DoorFrame.encode(),
                Semantic::Wall { room: RoomType::Kitchen }.encode(),
                Semantic::Ceiling.encode(),
                Semantic::Object { class: ObjectClass::Bed, instance: 3 }.encode(),
                Semantic::Object { class: ObjectClass::Bed, instance: 4 }.encode(),
            ];
            let sem = image_of_runs(w, h, &palette, runs.iter().copied());
            let centre = ColumnWindow::count(&sem, w, h, w / 3, 2 * w / 3);
            prop_assert_eq!(centre.openness().to_bits(), openness_per_pixel(&sem, w, h).to_bits());
        }
    }

    use super::*;
    use crate::oracle::frame::Frame;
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
        ask_with(f, target, history, malformed, "")
    }

    /// The action-score prompt as the agent renders it (history block when `history` is
    /// not empty), with `extra` appended.
    fn prompt_for(target: Category, history: &[Action], extra: &str) -> String {
        let p = crate::core::prompt::Prompts::default();
        let mut h = crate::core::history::ActionHistory::default();
        for &a in history {
            h.push(a, false);
        }
        p.render_action_scores(target, (!history.is_empty()).then_some((&h, 10))) + extra
    }

    fn request(images: Vec<Arc<Frame>>, prompt: String) -> VlmRequest {
        VlmRequest { model: SIM_VLM_MODEL.into(), prompt, template_sha256: "t".into(), images, params: SamplingParams::default() }
    }

    fn ask_with(f: Arc<Frame>, target: Category, history: Vec<Action>, malformed: f64, extra: &str) -> String {
        let mut vlm = SimulatedVlm::new(SimVlmConfig { malformed_rate: malformed, noise: 0.0, ..Default::default() });
        vlm.query(&request(vec![f], prompt_for(target, &history, extra))).unwrap().text
    }

    #[test]
    fn the_prompt_is_read_as_text() {
        use Action::*;
        let r = read_prompt(&prompt_for(Category::Sofa, &[TurnLeft, MoveForward, TurnRight], ""));
        assert_eq!(
            r,
            PromptReading { asks: Asks::ActionScores, target: Some(Category::Sofa), history: vec![TurnLeft, MoveForward, TurnRight] }
        );
        let r = read_prompt(&crate::core::prompt::Prompts::default().verify.render(Category::TvMonitor, None));
        assert_eq!((r.asks, r.target), (Asks::YesNo, Some(Category::TvMonitor)));
        assert!(r.history.is_empty());
        // Whole words only: "tvs" and "move_forwards" are not read.
        let r = read_prompt("Find the tvs; move_forwards. Go forward?");
        assert_eq!((r.target, r.history.len()), (None, 0));
    }

    #[test]
    fn a_field_the_live_request_lacks_cannot_change_a_simulated_answer() {
        // The one field of a request that is not sent (the template's hash, for the key)
        // changes nothing; what is sent (the prompt text) does.
        let hall = Semantic::Wall { room: RoomType::Hallway };
        let f = frame_with(hall, hall, hall);
        use Action::*;
        let vlm = SimulatedVlm::new(SimVlmConfig { noise: 0.0, malformed_rate: 0.0, ..Default::default() });
        let prompt = prompt_for(Category::Bed, &[TurnLeft, TurnRight, TurnLeft, TurnRight], "");
        let a = request(vec![f.clone()], prompt.clone());
        let mut b = a.clone();
        b.template_sha256 = "another template".into();
        assert_eq!(vlm.answer(&a.wire()).unwrap(), vlm.answer(&b.wire()).unwrap());
        // The history is read from the text: the same prompt without its list of actions
        // answers differently.
        let c = request(vec![f], prompt.replace("turn_left, turn_right, turn_left, turn_right", "none yet"));
        assert_ne!(vlm.answer(&a.wire()).unwrap(), vlm.answer(&c.wire()).unwrap());
    }

    #[test]
    fn verification_judges_only_what_is_inside_the_drawn_box() {
        // A couch on the left, a chair on the right: the question is about the box.
        let sofa = Semantic::Object { class: ObjectClass::Sofa, instance: 1 };
        let chair = Semantic::Object { class: ObjectClass::Chair, instance: 2 };
        let wall = Semantic::Wall { room: RoomType::LivingRoom };
        let f = frame_with(sofa, wall, chair);
        let vlm = SimulatedVlm::new(SimVlmConfig { verify_error: 0.0, malformed_rate: 0.0, ..Default::default() });
        let verify = |bbox: [f32; 4], mode| {
            let prompt = crate::core::prompt::Prompts::default().verify.render(Category::Sofa, None);
            let images = crate::core::verify_view::images(&f, bbox, mode);
            crate::oracle::vlm::parse::parse_verify(&vlm.answer(&request(images, prompt).wire()).unwrap().text).answer
        };
        use crate::core::verify_view::VerifyImage::*;
        for mode in [Boxed, Crop, Both] {
            assert_eq!(verify([1.0, 1.0, 8.0, 10.0], mode), Some(true), "{mode:?}: the box around the couch");
            assert_eq!(verify([21.0, 1.0, 28.0, 10.0], mode), Some(false), "{mode:?}: the box around the chair");
        }
    }

    #[test]
    fn similarity_follows_the_target_and_its_context() {
        let vlm = SimulatedVlm::new(SimVlmConfig { noise: 0.0, malformed_rate: 0.0, ..Default::default() });
        let sim = |f: Arc<Frame>| {
            let prompt = crate::core::prompt::Prompts::default().similarity.render(Category::Toilet, None);
            crate::oracle::vlm::parse::parse_similarity(&vlm.answer(&request(vec![f], prompt).wire()).unwrap().text).unwrap()
        };
        let bath = Semantic::Floor { room: RoomType::Bathroom };
        let kitchen = Semantic::Floor { room: RoomType::Kitchen };
        let toilet = Semantic::Object { class: ObjectClass::Toilet, instance: 3 };
        let (a, b, c) =
            (sim(frame_with(kitchen, kitchen, kitchen)), sim(frame_with(bath, bath, bath)), sim(frame_with(bath, toilet, bath)));
        assert!(a < b && b < c, "kitchen {a}, bathroom {b}, toilet {c}");
    }

    #[test]
    fn no_skill_gives_uninformative_scores() {
        let bath = Semantic::Floor { room: RoomType::Bathroom };
        let hall = Semantic::Wall { room: RoomType::Hallway };
        let f = frame_with(bath, hall, hall);
        let at = |skill: f64| {
            let vlm = SimulatedVlm::new(SimVlmConfig { noise: 0.0, malformed_rate: 0.0, skill, ..Default::default() });
            parse_scores(&vlm.answer(&request(vec![f.clone()], prompt_for(Category::Toilet, &[], "")).wire()).unwrap().text).scores
        };
        let s = at(0.0);
        assert_eq!([s.go_forward, s.go_backward, s.turn_right, s.turn_left], [Some(0.5); 4]);
        let (half, full) = (at(0.5), at(1.0));
        assert!(full.turn_left.unwrap() > half.turn_left.unwrap() && half.turn_left.unwrap() > 0.5, "{half:?} {full:?}");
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
                    let prompt = format!("\n(request {i})");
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
