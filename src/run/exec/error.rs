//! What can go wrong with an env in another process, typed: the command line, the start,
//! the env's own `error` replies, a broken protocol (after which the env is ended), and
//! what it sends that cannot be used (a camera, an observation, an episode listing). Each
//! error names the env it came from; the texts say what was received and what was expected.

use crate::protocol::shared::SharedFramesError;

/// Why an env cannot be used: its command, or what it did.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExecError {
    #[error("`{command}`: unbalanced quotes")]
    UnbalancedQuotes { command: String },
    #[error("exec: give the command that starts the env, e.g. exec:\"python -m histnav_env.reference\"")]
    NoCommand,
    #[error("cannot start `{command}`: {reason}")]
    Start { command: String, reason: String },
    /// The env answered with an `error` reply (it may serve the next request).
    #[error("env `{env}` says: {message}")]
    Says { env: String, message: String },
    /// The env broke the protocol, exited or hung, and was ended. `env` is its name (with
    /// the command when the name differs), `exit` how it exited when it did.
    #[error("env {env}: {problem}{exit}")]
    Broke { env: String, problem: Broken, exit: String },
    /// Its episode listing cannot be an episode set.
    #[error("env `{env}` {problem}")]
    Listing { env: String, problem: ListingProblem },
    /// It serves another camera than the run is configured for.
    #[error("env `{env}` serves a {served} camera, the run is configured for {configured}")]
    OtherCamera { env: String, served: String, configured: String },
}

/// How an env broke the protocol (`op` is the request it was answering).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Broken {
    #[error("no stdout")]
    NoStdout,
    #[error("a reply to {op} that is not protocol {protocol}: {reason}")]
    NotProtocol { op: &'static str, protocol: u32, reason: String },
    #[error("a reply to {op} (request #{seq}) without `seq`: protocol {protocol} pairs every reply with its request")]
    NoSeq { op: &'static str, seq: u64, protocol: u32 },
    #[error("a reply to request #{got} while #{asked} ({op}) was asked: an extra or a lost reply, which would pair every later answer with the wrong request")]
    WrongSeq { op: &'static str, got: u64, asked: u64 },
    #[error("a malformed reply to {op}: {reason}")]
    Malformed { op: &'static str, reason: String },
    #[error("a malformed observation in reply to {op}: {reason}")]
    MalformedObservation { op: &'static str, reason: String },
    #[error("it closed its stdout instead of answering {op}{sending}")]
    Closed { op: &'static str, sending: String },
    #[error("no answer to {op} within {seconds:.0} s (--env-timeout-s)")]
    Timeout { op: &'static str, seconds: f64 },
    #[error("answered {op} with {answer}")]
    Answered { op: &'static str, answer: &'static str },
    #[error("it speaks protocol {theirs}, histnav {ours}")]
    OtherProtocol { theirs: u32, ours: u32 },
    #[error("its hello declares a camera histnav cannot use: {0}")]
    Camera(CameraProblem),
    #[error("{0}")]
    Observation(ObservationProblem),
    #[error("a top-down map that cannot be drawn: {0}")]
    TopDown(String),
    #[error("measures that cannot be a result: {0}")]
    Measures(String),
    #[error("the metric `{name}` is {value}, not a number a results file can hold")]
    Metric { name: String, value: f64 },
    #[error("its episode listing is {bytes} bytes, over the {cap} cap (--max-env-listing-bytes raises it)")]
    ListingTooLarge { bytes: usize, cap: String },
}

/// Why a declared camera cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraProblem {
    #[error("{width}×{height} pixels (each side 1–{max})")]
    Sides { width: u32, height: u32, max: u32 },
    #[error("an HFOV of {0}° (it is within (0°, 180°))")]
    Hfov(f64),
    #[error("a depth range of {min}–{max} m (0 ≤ min < max, finite)")]
    DepthRange { min: f64, max: f64 },
    #[error("a camera height of {0} m")]
    Height(f64),
}

/// Why a received observation cannot be the agent's.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ObservationProblem {
    #[error("an observation of {width}×{height} with {rgb} RGB, {depth} depth and {semantic} semantic bytes (expected {}, {} and 0 or {})", 3 * pixels(*width, *height), 4 * pixels(*width, *height), 4 * pixels(*width, *height))]
    Sizes { width: u32, height: u32, rgb: usize, depth: usize, semantic: usize },
    #[error("an observation whose pose is not finite")]
    PoseNotFinite,
    #[error("an observation whose pose ({x}, {y}) is more than {max} m from the episode's start: no building is that large (are the units metres?)")]
    PoseTooFar { x: f64, y: f64, max: f64 },
    #[error("an observation of {width}×{height} from an env whose hello declared a {camera_width}×{camera_height} camera")]
    OtherCamera { width: u32, height: u32, camera_width: u32, camera_height: u32 },
    #[error("an observation with its pixels both in the message and in the shared file")]
    PixelsTwice,
    #[error("an observation in a shared frames file it was never given")]
    NoSharedFile,
    #[error(transparent)]
    Shared(#[from] SharedFramesError),
}

fn pixels(width: u32, height: u32) -> usize {
    width as usize * height as usize
}

/// Why an env's episode listing cannot be a set.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ListingProblem {
    #[error("lists an episode id `{id}` that cannot name a file: {why}")]
    BadId { id: String, why: String },
    #[error("lists the episode id `{0}` twice")]
    Twice(String),
    #[error("lists episode `{0}` with a start pose or distance that is not finite")]
    NotFinite(String),
}
