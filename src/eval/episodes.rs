//! Episode sets: `builtin:N@SEED` (generated) or a JSON file.
//!
//! Generation is a pure function of (N, SEED): episode i draws its scene seed, target
//! category (among those present in that house) and start pose (a random navigable cell
//! from which the success region is reachable, at least 1.5 m geodesic away, random yaw)
//! from a ChaCha8 stream seeded by SEED.

use crate::math::{Pose2, TAU};
use crate::sim::category::ObjectClass;
use crate::sim::scene::Scene;
use crate::task::Category;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeSpec {
    pub id: String,
    pub scene_seed: u64,
    pub target: Category,
    pub start: Pose2,
    /// Geodesic start → success-region distance (ℓ of SPL), metres.
    #[serde(default)]
    pub geodesic_distance: f64,
    /// The builtin house's out-of-place share (`sim::house`); absent: the default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub misplaced: Option<f64>,
}

impl EpisodeSpec {
    /// The builtin scene of this episode.
    pub fn scene(&self) -> Scene {
        builtin_scene(self.scene_seed, self.misplaced)
    }
}

/// The builtin scene of a house seed with an out-of-place share (None: the default).
fn builtin_scene(seed: u64, misplaced: Option<f64>) -> Scene {
    Scene::new(crate::sim::House::generate_with(seed, misplaced.unwrap_or(crate::sim::house::MISPLACED_SHARE)))
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSet {
    /// How the set was made (`builtin:N@SEED` or the file it came from).
    pub source: String,
    pub episodes: Vec<EpisodeSpec>,
}

#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    #[error("bad episode set `{0}`: expected builtin:N@SEED[,misplaced=F] (e.g. builtin:20@7, builtin:20@7,misplaced=0.3; F in [0, 1]) or a path to a .json file")]
    BadSpec(String),
    #[error("cannot read episode file {path}: {source}")]
    Read { path: String, source: std::io::Error },
    #[error("episode file {path} does not parse: {message}")]
    Parse { path: String, message: String },
    #[error("episode file {path}: episode `{id}`: {message}")]
    Invalid { path: String, id: String, message: String },
}

impl EpisodeSet {
    /// Parses `builtin:N@SEED` or reads a JSON file (a set object or a bare array) of at
    /// most [`MAX_EPISODE_FILE_BYTES`].
    pub fn from_arg(arg: &str) -> Result<EpisodeSet, EpisodeError> {
        Self::from_arg_capped(arg, MAX_EPISODE_FILE_BYTES)
    }

    /// [`EpisodeSet::from_arg`] with a file of at most `max_file_bytes`.
    pub fn from_arg_capped(arg: &str, max_file_bytes: u64) -> Result<EpisodeSet, EpisodeError> {
        if let Some(rest) = arg.strip_prefix("builtin:") {
            // builtin:N@SEED[,misplaced=F]
            let (rest, misplaced) = match rest.split_once(',') {
                Some((r, opt)) => {
                    let f = opt
                        .strip_prefix("misplaced=")
                        .and_then(|v| v.parse::<f64>().ok())
                        .filter(|v| (0.0..=1.0).contains(v))
                        .ok_or_else(|| EpisodeError::BadSpec(arg.into()))?;
                    (r, Some(f))
                }
                None => (rest, None),
            };
            let (n, seed) = rest.split_once('@').ok_or_else(|| EpisodeError::BadSpec(arg.into()))?;
            let n: usize = n.parse().map_err(|_| EpisodeError::BadSpec(arg.into()))?;
            let seed: u64 = seed.parse().map_err(|_| EpisodeError::BadSpec(arg.into()))?;
            if n == 0 || n > 100_000 {
                return Err(EpisodeError::BadSpec(arg.into()));
            }
            return Ok(generate_with(n, seed, misplaced));
        }
        if !arg.ends_with(".json") && !Path::new(arg).exists() {
            return Err(EpisodeError::BadSpec(arg.into()));
        }
        read_file(Path::new(arg), max_file_bytes)
    }
}

/// Episode files larger than this are refused by default (a set of 100 000 episodes is
/// about 20 MB; `--max-episode-file-bytes` sets another cap).
pub const MAX_EPISODE_FILE_BYTES: u64 = 64 << 20;

/// The longest episode id: ids name trace and picture files.
pub const MAX_ID_LEN: usize = 128;

/// Why `id` cannot name an episode, if it cannot: ids become file names
/// (`<id>.<policy>.mcap`), so they are 1–128 characters of `A–Z a–z 0–9 . _ -`, not
/// starting with `.` — nothing that can leave a directory or make one.
pub fn id_problem(id: &str) -> Option<String> {
    if id.is_empty() || id.len() > MAX_ID_LEN {
        return Some(format!("an id is 1–{MAX_ID_LEN} characters long"));
    }
    if let Some(c) = id.chars().find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'))) {
        return Some(format!("an id holds only A–Z, a–z, 0–9, `.`, `_` and `-` (it names files), not {c:?}"));
    }
    id.starts_with('.').then(|| "an id may not start with `.` (it names files)".into())
}

fn read_file(path: &Path, cap: u64) -> Result<EpisodeSet, EpisodeError> {
    let p = path.display().to_string();
    let text = read_capped(path, cap, "--max-episode-file-bytes").map_err(|source| EpisodeError::Read { path: p.clone(), source })?;
    let value: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| EpisodeError::Parse { path: p.clone(), message: e.to_string() })?;
    #[derive(Deserialize)]
    struct SetShape {
        episodes: Vec<EpisodeSpec>,
    }
    let episodes: Vec<EpisodeSpec> =
        if value.is_array() { serde_json::from_value(value) } else { serde_json::from_value::<SetShape>(value).map(|s| s.episodes) }
            .map_err(|e| EpisodeError::Parse { path: p.clone(), message: e.to_string() })?;
    let mut ids = std::collections::BTreeSet::new();
    for e in &episodes {
        if let Some(why) = id_problem(&e.id) {
            return Err(EpisodeError::Invalid { path: p.clone(), id: e.id.escape_debug().to_string(), message: why });
        }
        if !ids.insert(e.id.as_str()) {
            return Err(EpisodeError::Invalid {
                path: p.clone(),
                id: e.id.clone(),
                message: "the id is given twice (each names its own trace)".into(),
            });
        }
        if !(e.start.x.is_finite() && e.start.y.is_finite() && e.start.yaw.is_finite()) {
            return Err(EpisodeError::Invalid { path: p.clone(), id: e.id.clone(), message: "start pose is not finite".into() });
        }
        let scene = e.scene();
        if scene.house.objects_of(ObjectClass::of(e.target)).next().is_none() {
            return Err(EpisodeError::Invalid {
                path: p.clone(),
                id: e.id.clone(),
                message: format!("scene {} has no {}", e.scene_seed, e.target),
            });
        }
        if !scene.disc_free(e.start.x, e.start.y) {
            return Err(EpisodeError::Invalid {
                path: p.clone(),
                id: e.id.clone(),
                message: "start pose is not on a navigable cell".into(),
            });
        }
    }
    Ok(EpisodeSet { source: p, episodes })
}

/// A regular text file of at most `cap` bytes (a larger one, or anything but a regular
/// file — a FIFO, `/dev/zero` — is an error before it is read into memory; the error names `option`, which
/// raises the cap).
pub fn read_capped(path: &Path, cap: u64, option: &str) -> std::io::Result<String> {
    use std::io::Read;
    // A FIFO would block the open, a device (`/dev/zero`) never end: refused unopened.
    if !std::fs::metadata(path)?.file_type().is_file() {
        return Err(std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a regular file"));
    }
    let mut text = String::new();
    std::fs::File::open(path)?.take(cap.saturating_add(1)).read_to_string(&mut text)?;
    if text.len() as u64 > cap {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("larger than the {} cap ({option} raises it)", crate::math::human_bytes(cap)),
        ));
    }
    Ok(text)
}

/// Generates `builtin:N@SEED`.
pub fn generate(n: usize, seed: u64) -> EpisodeSet {
    generate_with(n, seed, None)
}

/// Generates `builtin:N@SEED,misplaced=F` (None: the default share).
pub fn generate_with(n: usize, seed: u64, misplaced: Option<f64>) -> EpisodeSet {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut episodes = Vec::with_capacity(n);
    while episodes.len() < n {
        let scene_seed: u64 = rng.random();
        let scene = builtin_scene(scene_seed, misplaced);
        let present: Vec<Category> =
            Category::ALL.into_iter().filter(|c| scene.house.objects_of(ObjectClass::of(*c)).next().is_some()).collect();
        if present.is_empty() {
            continue;
        }
        let target = present[rng.random_range(0..present.len())];
        let field = scene.goal_field(target);
        let nav = &scene.nav;
        let candidates: Vec<usize> =
            (0..nav.free.len()).filter(|&i| nav.free[i] && field.dist[i].is_finite() && field.dist[i] >= 1.5).collect();
        if candidates.is_empty() {
            continue;
        }
        let c = candidates[rng.random_range(0..candidates.len())];
        let (x, y) = nav.center(c);
        let yaw = (rng.random::<f64>() * TAU * 1000.0).round() / 1000.0 - crate::math::PI;
        let i = episodes.len();
        episodes.push(EpisodeSpec {
            id: format!("builtin-{seed}-{i:04}"),
            scene_seed,
            target,
            start: Pose2::new((x * 1000.0).round() / 1000.0, (y * 1000.0).round() / 1000.0, yaw),
            geodesic_distance: (field.dist[c] * 1000.0).round() / 1000.0,
            misplaced,
        });
    }
    let source = match misplaced {
        Some(f) => format!("builtin:{n}@{seed},misplaced={f}"),
        None => format!("builtin:{n}@{seed}"),
    };
    EpisodeSet { source, episodes }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_that_could_leave_a_directory_are_refused() {
        for bad in ["../../escape", "/abs/path", "sub/dir/ep", "", ".hidden", "a b", "x\\y", "tab\tid", &"a".repeat(129)] {
            assert!(id_problem(bad).is_some(), "{bad:?} accepted");
        }
        for good in ["builtin-2024-0010", "hm3d_val.ep-17", "A.b_c-9"] {
            assert_eq!(id_problem(good), None, "{good}");
        }
        assert!(generate(5, 3).episodes.iter().all(|e| id_problem(&e.id).is_none()));
        // The out-of-place share is part of the set and of each episode.
        let m = EpisodeSet::from_arg("builtin:3@3,misplaced=0").unwrap();
        assert_eq!(m.source, "builtin:3@3,misplaced=0");
        assert!(m.episodes.iter().all(|e| e.misplaced == Some(0.0)));
        for bad in ["builtin:3@3,misplaced=2", "builtin:3@3,misplaced=x", "builtin:3@3,other=1"] {
            assert!(EpisodeSet::from_arg(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn generation_is_deterministic() {
        let a = serde_json::to_string(&generate(5, 9)).unwrap();
        let b = serde_json::to_string(&generate(5, 9)).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, serde_json::to_string(&generate(5, 10)).unwrap());
        // A prefix of a larger set is the smaller set.
        let big = generate(8, 9);
        assert_eq!(big.episodes[..5], generate(5, 9).episodes[..]);
    }

    #[test]
    fn bad_specs_are_errors() {
        for bad in ["builtin:x@y", "builtin:5", "builtin:0@1", "builtin:-3@1", "nonsense"] {
            assert!(matches!(EpisodeSet::from_arg(bad), Err(EpisodeError::BadSpec(_))), "{bad}");
        }
    }
}
