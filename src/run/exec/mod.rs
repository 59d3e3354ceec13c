//! `--sim exec:"CMD ARGS"`: an environment in another process, over the environment
//! protocol ([`crate::protocol`], docs/env-protocol.md). A child is spawned, greeted (its
//! protocol version checked, shared frames set up when it offers them), then reset to one
//! episode after another by id and stepped; at most one child per worker thread runs, and
//! one that failed is ended and never used again. At the end of the run each is closed.
//! Its stderr passes through as the env's log.
//!
//! Failure is never silent and never a panic: a malformed message, a child that exits,
//! one that hangs past the timeout or speaks another protocol version is an
//! [`EnvError::Failed`] naming the env, the command and what it said; the episode ends
//! there (its trace keeps every completed step) and the run goes on or stops as
//! `--on-env-error` says.

use crate::eval::config::RunConfig;
use crate::eval::episodes::{EpisodeSet, EpisodeSpec};
use crate::math::Pose2;
use crate::oracle::env::{CameraSpec, Env, EnvError, EpisodeMeasures, Observation, MAX_POSE_M};
use crate::oracle::frame::Frame;
use crate::protocol::framing::{read_frame, write_message, FrameError, MAX_MESSAGE_BYTES};
use crate::protocol::messages::{EpisodeInfo, Hello, Numbered, ObservationRef, Reply, Request, SeqOf, PROTOCOL_VERSION};
use crate::protocol::shared::{file_bytes, FrameReader};
use crate::run::set::World;
use crate::run::RunError;
use crate::sim::Scene;
use crate::task::Action;
pub use error::{Broken, CameraProblem, ExecError, ListingProblem, ObservationProblem};
use std::collections::BTreeMap;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::Arc;
use std::time::Duration;

mod error;

/// How long an env may take to answer one request (a Habitat scene load takes seconds).
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(120);

/// A command line that starts an env: the program and its arguments.
#[derive(Debug, Clone, PartialEq)]
pub struct ExecSpec {
    pub argv: Vec<String>,
    pub timeout: Duration,
    /// Take frames through a shared file when the env offers to (`--env-frames shared`,
    /// the default); false keeps them in the messages (`pipe`).
    pub shared_frames: bool,
}

impl ExecSpec {
    /// `CMD ARGS` split as a POSIX shell would (quotes, escapes), without running a shell.
    pub fn parse(command: &str, timeout: Duration) -> Result<ExecSpec, ExecError> {
        let argv = shlex::split(command).ok_or_else(|| ExecError::UnbalancedQuotes { command: command.into() })?;
        if argv.is_empty() {
            return Err(ExecError::NoCommand);
        }
        Ok(ExecSpec { argv, timeout, shared_frames: true })
    }
    pub fn display(&self) -> String {
        self.argv.join(" ")
    }
}

/// A running env child: requests go to its stdin, whole replies come from a reader thread.
struct Session {
    spec: ExecSpec,
    name: String,
    child: Child,
    stdin: Option<ChildStdin>,
    replies: Receiver<Result<Vec<u8>, FrameError>>,
    /// The shared frames file, once the env has mapped it.
    frames: Option<FrameReader>,
    /// It failed (and was ended): never used again.
    broken: bool,
    /// The camera its hello declared: every observation must be of it.
    camera: Option<CameraSpec>,
    /// The next request's number: its reply must echo it.
    next_seq: u64,
}

impl Session {
    fn start(spec: &ExecSpec) -> Result<Session, ExecError> {
        let mut command = Command::new(&spec.argv[0]);
        command.args(&spec.argv[1..]).stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::inherit());
        // In a process group of its own, so ending the env ends what it started too
        // (`sh -c '… python …'`), and a Ctrl-C at the terminal reaches histnav, which ends
        // its envs itself.
        #[cfg(unix)]
        std::os::unix::process::CommandExt::process_group(&mut command, 0);
        let mut child = command.spawn().map_err(|e| ExecError::Start { command: spec.display(), reason: e.to_string() })?;
        let Some(mut stdout) = child.stdout.take() else {
            return Err(ExecError::Broke { env: format!("`{}`", spec.display()), problem: Broken::NoStdout, exit: String::new() });
        };
        grow_pipe(&stdout);
        let stdin = child.stdin.take();
        let (tx, rx) = std::sync::mpsc::sync_channel(1);
        std::thread::spawn(move || loop {
            let r = read_frame(&mut stdout, MAX_MESSAGE_BYTES);
            let end = r.is_err();
            if tx.send(r).is_err() || end {
                return;
            }
        });
        Ok(Session {
            spec: spec.clone(),
            name: spec.display(),
            child,
            stdin,
            replies: rx,
            frames: None,
            broken: false,
            camera: None,
            next_seq: 0,
        })
    }

    /// Whether it can serve another episode: it never failed and it is still running.
    fn healthy(&mut self) -> bool {
        !self.broken && self.stdin.is_some() && self.child.try_wait().is_ok_and(|s| s.is_none())
    }

    /// Ends the env and everything in its process group.
    fn kill(&mut self) {
        #[cfg(unix)]
        if let Ok(pid) = i32::try_from(self.child.id()) {
            // SAFETY: signalling the process group this process created for its child.
            unsafe {
                libc::kill(-pid, libc::SIGKILL);
            }
        }
        let _ = self.child.kill();
    }

    /// Ends the env, which broke the protocol: the error names it and how it exited.
    fn fail(&mut self, problem: Broken) -> ExecError {
        self.broken = true;
        self.kill();
        let exit = self.child.wait().ok().map(|s| format!(" (it exited: {s})")).unwrap_or_default();
        let cmd = self.spec.display();
        let env = if self.name == cmd { format!("`{cmd}`") } else { format!("`{}` (`{cmd}`)", self.name) };
        ExecError::Broke { env, problem, exit }
    }

    /// One request, one reply; an `error` reply comes back as its text.
    fn ask(&mut self, req: &Request) -> Result<Reply, ExecError> {
        let bytes = self.exchange(req)?;
        self.decode(req, &bytes)
    }

    fn decode(&mut self, req: &Request, bytes: &[u8]) -> Result<Reply, ExecError> {
        match rmp_serde::from_slice::<Reply>(bytes) {
            Ok(Reply::Error { message }) => Err(ExecError::Says { env: self.name.clone(), message }),
            Ok(r) => Ok(r),
            Err(e) => Err(self.fail(Broken::NotProtocol { op: op(req), protocol: PROTOCOL_VERSION, reason: e.to_string() })),
        }
    }

    /// An observation reply, decoded straight into its struct: a whole frame does not go
    /// through serde's buffering of internally tagged enums (a copy of every byte).
    fn ask_observation(&mut self, req: &Request) -> Result<(Observation, Latest), ExecError> {
        #[derive(serde::Deserialize)]
        struct Kind {
            #[serde(rename = "type")]
            kind: String,
        }
        let bytes = self.exchange(req)?;
        match rmp_serde::from_slice::<Kind>(&bytes) {
            Ok(k) if k.kind == "observation" => {
                let mut m = rmp_serde::from_slice::<ObservationRef<'_>>(&bytes)
                    .map_err(|e| self.fail(Broken::MalformedObservation { op: op(req), reason: e.to_string() }))?;
                let obs = match (m.shared, self.frames.as_ref()) {
                    (None, _) => self.sized(&m).and_then(|()| to_observation(&mut m)),
                    // The pixels lie in the shared file: read them from there.
                    (Some(shared), Some(file)) => {
                        self.sized(&m).and_then(|()| Ok(file.read(m.width, m.height, shared)?)).and_then(|planes| {
                            if !(m.rgb.is_empty() && m.depth.is_empty() && m.semantic.is_empty()) {
                                return Err(ObservationProblem::PixelsTwice);
                            }
                            m.rgb = std::borrow::Cow::Owned(planes.rgb);
                            m.depth = std::borrow::Cow::Owned(planes.depth);
                            m.semantic = std::borrow::Cow::Owned(planes.semantic);
                            to_observation(&mut m)
                        })
                    }
                    (Some(_), None) => Err(ObservationProblem::NoSharedFile),
                };
                if let Some(why) = m.top_down.as_ref().and_then(|t| t.problem()) {
                    return Err(self.fail(Broken::TopDown(why)));
                }
                let latest = Latest { done: m.done, measures: m.measures, metrics: m.metrics, top_down: m.top_down.map(Arc::new) };
                let obs = obs.map_err(|e| self.fail(Broken::Observation(e)))?;
                if let Some(why) = latest.measures.as_ref().and_then(|x| x.problem()) {
                    return Err(self.fail(Broken::Measures(why)));
                }
                if let Some((k, v)) = latest.metrics.iter().find(|(_, v)| !v.is_finite()) {
                    return Err(self.fail(Broken::Metric { name: k.clone(), value: *v }));
                }
                Ok((obs, latest))
            }
            _ => {
                let other = self.decode(req, &bytes)?;
                Err(self.fail(Broken::Answered { op: op(req), answer: kind(&other) }))
            }
        }
    }

    /// That an observation is of the camera the env's hello declared (the agent's maps are
    /// sized by it).
    fn sized(&self, m: &ObservationRef<'_>) -> Result<(), ObservationProblem> {
        match self.camera {
            Some(c) if (m.width, m.height) != (c.width, c.height) => {
                Err(ObservationProblem::OtherCamera { width: m.width, height: m.height, camera_width: c.width, camera_height: c.height })
            }
            _ => Ok(()),
        }
    }

    /// Sends one request and waits for the bytes of one reply.
    fn exchange(&mut self, req: &Request) -> Result<Vec<u8>, ExecError> {
        let seq = self.next_seq;
        self.next_seq += 1;
        let sent = match self.stdin.as_mut() {
            Some(w) => write_message(w, &Numbered { seq: Some(seq), body: req }).map_err(|e| e.to_string()),
            None => Err("its stdin is closed".into()),
        };
        // A child that exited may still have answered before it went: its reply is read
        // even when the request could not be sent.
        let unsent = sent.err();
        match self.replies.recv_timeout(self.spec.timeout) {
            Ok(Ok(b)) => match rmp_serde::from_slice::<SeqOf>(&b).map(|s| s.seq) {
                Ok(Some(s)) if s == seq => Ok(b),
                // An env of another protocol answers hello without a seq: the version
                // check that follows names it.
                Ok(None) if matches!(req, Request::Hello { .. }) => Ok(b),
                Ok(None) => Err(self.fail(Broken::NoSeq { op: op(req), seq, protocol: PROTOCOL_VERSION })),
                Ok(Some(s)) => Err(self.fail(Broken::WrongSeq { op: op(req), got: s, asked: seq })),
                Err(e) => Err(self.fail(Broken::Malformed { op: op(req), reason: e.to_string() })),
            },
            Ok(Err(FrameError::Closed { at_boundary: true, .. })) | Err(RecvTimeoutError::Disconnected) => {
                let sending = unsent.map(|e| format!(" (sending it: {e})")).unwrap_or_default();
                Err(self.fail(Broken::Closed { op: op(req), sending }))
            }
            Ok(Err(e)) => Err(self.fail(Broken::Malformed { op: op(req), reason: e.to_string() })),
            Err(RecvTimeoutError::Timeout) => Err(self.fail(Broken::Timeout { op: op(req), seconds: self.spec.timeout.as_secs_f64() })),
        }
    }

    /// Greets the env; with `share`, takes frames through a shared file if it offers to.
    fn hello(&mut self, share: bool) -> Result<Hello, ExecError> {
        match self.ask(&Request::Hello { protocol: PROTOCOL_VERSION })? {
            Reply::Hello(h) if h.protocol == PROTOCOL_VERSION => {
                self.name = format!("{} {}", h.name, h.version);
                if let Err(why) = camera_problem(&h.camera) {
                    return Err(self.fail(Broken::Camera(why)));
                }
                self.camera = Some(h.camera);
                if share && h.shared_frames && self.spec.shared_frames {
                    self.share_frames(&h.camera)?;
                }
                Ok(h)
            }
            Reply::Hello(h) => Err(self.fail(Broken::OtherProtocol { theirs: h.protocol, ours: PROTOCOL_VERSION })),
            other => Err(self.fail(Broken::Answered { op: "hello", answer: kind(&other) })),
        }
    }

    /// Offers the env a shared frames file for its camera. A file that cannot be made
    /// here keeps the frames in the messages; an env that cannot map it says why, and the
    /// frames stay in the messages too.
    fn share_frames(&mut self, camera: &CameraSpec) -> Result<(), ExecError> {
        let bytes = file_bytes(camera.width, camera.height);
        let Ok((file, path)) = FrameReader::create(bytes) else {
            return Ok(());
        };
        let req = Request::Frames { path: path.display().to_string(), bytes };
        let answer = self.exchange(&req);
        // Both sides have it open now (or never will): its name is no longer needed.
        let _ = std::fs::remove_file(&path);
        match answer.and_then(|b| match rmp_serde::from_slice::<Reply>(&b) {
            Ok(r) => Ok(r),
            Err(e) => Err(self.fail(Broken::NotProtocol { op: "frames", protocol: PROTOCOL_VERSION, reason: e.to_string() })),
        })? {
            Reply::Ready => {
                tracing::debug!("env `{}` sends frames through a shared file ({bytes} bytes, {})", self.name, path.display());
                self.frames = Some(file)
            }
            Reply::Error { message } => tracing::debug!("env `{}` keeps frames in its messages: {message}", self.name),
            other => return Err(self.fail(Broken::Answered { op: op(&req), answer: kind(&other) })),
        }
        Ok(())
    }

    fn close(&mut self) {
        if !self.child.try_wait().is_ok_and(|s| s.is_some()) {
            let _ = self.ask(&Request::Close);
        }
        self.stdin = None;
        // A child that does not exit after `close` is ended.
        for _ in 0..50 {
            if self.child.try_wait().is_ok_and(|s| s.is_some()) {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        self.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        self.close();
    }
}

/// Frames are megabytes: a 1 MB pipe (Linux's default limit for unprivileged processes)
/// instead of 64 KB wakes the reader 16 times less often. Best effort: a failure changes
/// only speed.
fn grow_pipe(pipe: &std::process::ChildStdout) {
    #[cfg(target_os = "linux")]
    {
        use std::os::fd::AsRawFd;
        // SAFETY: fcntl on a file descriptor this process owns, with an integer argument.
        unsafe {
            libc::fcntl(pipe.as_raw_fd(), libc::F_SETPIPE_SZ, 1 << 20);
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = pipe;
}

fn op(r: &Request) -> &'static str {
    match r {
        Request::Hello { .. } => "hello",
        Request::Frames { .. } => "frames",
        Request::Episodes => "episodes",
        Request::Reset { .. } => "reset",
        Request::Step { .. } => "step",
        Request::Close => "close",
    }
}

fn kind(r: &Reply) -> &'static str {
    match r {
        Reply::Hello(_) => "hello",
        Reply::Episodes { .. } => "episodes",
        Reply::Observation(_) => "an observation",
        Reply::Ready => "ready",
        Reply::Bye => "bye",
        Reply::Error { .. } => "an error",
    }
}

/// The largest camera side an env may declare (as `--resolution`'s). It also bounds the
/// shared frames file (11·W·H bytes, 176 MiB at most) below the message cap, so a frame
/// too large for the pipe never reaches the file either.
pub const MAX_CAMERA_SIDE: u32 = 4096;
const _: () = assert!(11 * (MAX_CAMERA_SIDE as u64) * (MAX_CAMERA_SIDE as u64) <= MAX_MESSAGE_BYTES as u64);

/// Why a declared camera cannot be used, if it cannot: its sides within 1–4096, the
/// horizontal field of view within (0°, 180°), 0 ≤ min depth < max depth, a finite height.
pub fn camera_problem(c: &CameraSpec) -> Result<(), CameraProblem> {
    if !(1..=MAX_CAMERA_SIDE).contains(&c.width) || !(1..=MAX_CAMERA_SIDE).contains(&c.height) {
        return Err(CameraProblem::Sides { width: c.width, height: c.height, max: MAX_CAMERA_SIDE });
    }
    if !(c.hfov_deg > 0.0 && c.hfov_deg < 180.0) {
        return Err(CameraProblem::Hfov(c.hfov_deg));
    }
    if !(c.min_depth >= 0.0 && c.min_depth < c.max_depth && c.max_depth.is_finite()) {
        return Err(CameraProblem::DepthRange { min: c.min_depth, max: c.max_depth });
    }
    if !c.height_m.is_finite() {
        return Err(CameraProblem::Height(c.height_m));
    }
    Ok(())
}

/// The largest episode listing read from an env by default, in bytes (about 80 000
/// episodes; `--max-env-listing-bytes` raises it).
pub const MAX_LISTING_BYTES: u64 = 16 << 20;

/// What an env says about itself and its episodes (one short session). A listing larger
/// than `max_listing_bytes` is refused before it is decoded.
pub fn probe(spec: &ExecSpec, max_listing_bytes: u64) -> Result<(Hello, Vec<EpisodeInfo>), ExecError> {
    let mut s = Session::start(spec)?;
    let hello = s.hello(false)?;
    let req = Request::Episodes;
    let bytes = s.exchange(&req)?;
    if bytes.len() as u64 > max_listing_bytes {
        return Err(s.fail(Broken::ListingTooLarge { bytes: bytes.len(), cap: crate::math::human_bytes(max_listing_bytes) }));
    }
    match s.decode(&req, &bytes)? {
        Reply::Episodes { episodes } => Ok((hello, episodes)),
        other => Err(s.fail(Broken::Answered { op: "episodes", answer: kind(&other) })),
    }
}

/// The env's own episodes as a set (`--episodes sim` or `sim:N`, the first N), from what
/// [`probe`] heard.
pub fn episode_set(hello: &Hello, episodes: &[EpisodeInfo], first: Option<usize>) -> Result<EpisodeSet, ExecError> {
    let n = first.unwrap_or(episodes.len()).min(episodes.len());
    let listing = |problem| ExecError::Listing { env: format!("{} {}", hello.name, hello.version), problem };
    // Ids name trace files: an env's ids are checked as an episode file's are.
    let mut seen = std::collections::BTreeSet::new();
    for e in &episodes[..n] {
        if let Some(why) = crate::eval::episodes::id_problem(&e.id) {
            return Err(listing(ListingProblem::BadId { id: e.id.escape_debug().to_string(), why: why.to_string() }));
        }
        if !seen.insert(e.id.as_str()) {
            return Err(listing(ListingProblem::Twice(e.id.clone())));
        }
        if !(e.start.x.is_finite() && e.start.y.is_finite() && e.start.yaw.is_finite() && e.geodesic_distance.is_finite()) {
            return Err(listing(ListingProblem::NotFinite(e.id.clone())));
        }
    }
    let episodes = episodes[..n]
        .iter()
        .map(|e| EpisodeSpec {
            id: e.id.clone(),
            scene_seed: e.extra.get("scene_seed").and_then(|s| s.parse().ok()).unwrap_or(0),
            target: e.target,
            start: Pose2::new(e.start.x, e.start.y, e.start.yaw),
            geodesic_distance: e.geodesic_distance,
            misplaced: e.extra.get("misplaced").and_then(|s| s.parse().ok()),
        })
        .collect();
    let source = match first {
        Some(n) => format!("sim:{n} ({} {})", hello.name, hello.version),
        None => format!("sim ({} {})", hello.name, hello.version),
    };
    Ok(EpisodeSet { source, episodes })
}

/// What the env said last besides the frame: whether the episode is over and, at its end,
/// the measures and the env's metrics.
struct Latest {
    done: bool,
    measures: Option<EpisodeMeasures>,
    metrics: BTreeMap<String, f64>,
    top_down: Option<Arc<crate::oracle::env::TopDown>>,
}

/// Env processes that finished an episode, waiting for the next one (each serves one
/// episode at a time; `reset` starts the next).
type Idle = Arc<std::sync::Mutex<Vec<(Session, Hello)>>>;

/// One episode in an env child.
pub struct ExecEnv {
    /// Taken back into the pool it came from when the episode is done with.
    session: Option<Session>,
    pool: Idle,
    hello: Hello,
    episode: String,
    last: Option<Latest>,
    /// The last observation's step and pose (what `measures` and `true_pose` fall back on).
    at: (u32, Pose2),
    /// The env's top-down map of the episode, when its reset sent one.
    top_down: Option<Arc<crate::oracle::env::TopDown>>,
}

impl ExecEnv {
    /// An episode in an idle env process of `pool`, or a new one; the process goes back to
    /// the pool after the episode unless it failed.
    fn open(spec: &ExecSpec, episode: &str, pool: &Idle) -> Result<ExecEnv, ExecError> {
        let idle = pool.lock().unwrap_or_else(|e| e.into_inner()).pop();
        let (session, hello) = match idle {
            Some(s) => s,
            None => {
                let mut session = Session::start(spec)?;
                let hello = session.hello(true)?;
                (session, hello)
            }
        };
        Ok(ExecEnv {
            session: Some(session),
            pool: pool.clone(),
            hello,
            episode: episode.to_string(),
            last: None,
            at: (0, Pose2::default()),
            top_down: None,
        })
    }
    pub fn hello(&self) -> &Hello {
        &self.hello
    }

    fn observe(&mut self, req: Request) -> Result<Observation, EnvError> {
        let session = self.session.as_mut().ok_or_else(|| EnvError::Failed("the env process is gone".into()))?;
        let (obs, mut meta) = session.ask_observation(&req).map_err(|e| EnvError::Failed(e.to_string()))?;
        if let Some(t) = meta.top_down.take() {
            self.top_down = Some(t);
        }
        self.last = Some(meta);
        self.at = (obs.step, obs.odometry);
        Ok(obs)
    }
}

/// A received observation as histnav's observation, its sizes checked. Its RGB is taken
/// from `m` (moved when `m` owns it — read from the shared frames file — else copied once
/// out of the received bytes); the rest of `m` is left as it was.
pub fn to_observation(m: &mut ObservationRef<'_>) -> Result<Observation, ObservationProblem> {
    let n = m.width as usize * m.height as usize;
    if m.width == 0
        || m.height == 0
        || m.rgb.len() != 3 * n
        || m.depth.len() != 4 * n
        || !(m.semantic.is_empty() || m.semantic.len() == 4 * n)
    {
        return Err(ObservationProblem::Sizes {
            width: m.width,
            height: m.height,
            rgb: m.rgb.len(),
            depth: m.depth.len(),
            semantic: m.semantic.len(),
        });
    }
    if !(m.pose.x.is_finite() && m.pose.y.is_finite() && m.pose.yaw.is_finite()) {
        return Err(ObservationProblem::PoseNotFinite);
    }
    if m.pose.x.abs() > MAX_POSE_M || m.pose.y.abs() > MAX_POSE_M {
        return Err(ObservationProblem::PoseTooFar { x: m.pose.x, y: m.pose.y, max: MAX_POSE_M });
    }
    let depth = crate::protocol::pixels::from_le_bytes::<f32>(&m.depth);
    let semantic = (!m.semantic.is_empty()).then(|| crate::protocol::pixels::from_le_bytes::<u32>(&m.semantic));
    let rgb = std::mem::take(&mut m.rgb).into_owned();
    Ok(Observation {
        step: m.step,
        frame: Arc::new(Frame::new(m.width, m.height, rgb, depth, semantic)),
        odometry: Pose2::new(m.pose.x, m.pose.y, m.pose.yaw),
    })
}

impl Drop for ExecEnv {
    fn drop(&mut self) {
        if let Some(mut s) = self.session.take() {
            if s.healthy() {
                self.pool.lock().unwrap_or_else(|e| e.into_inner()).push((s, self.hello.clone()));
            }
        }
    }
}

impl Env for ExecEnv {
    fn camera(&self) -> CameraSpec {
        self.hello.camera
    }
    fn reset(&mut self) -> Result<Observation, EnvError> {
        self.observe(Request::Reset { episode_id: self.episode.clone() })
    }
    fn step(&mut self, action: Action) -> Result<Observation, EnvError> {
        if self.last.as_ref().is_some_and(|m| m.done) {
            return Err(EnvError::EpisodeOver);
        }
        self.observe(Request::Step { action })
    }
    fn measures(&self) -> EpisodeMeasures {
        self.last.as_ref().and_then(|m| m.measures).unwrap_or(EpisodeMeasures::unfinished(self.at.0))
    }
    fn true_pose(&self) -> Pose2 {
        self.at.1
    }
    fn done(&self) -> bool {
        self.last.as_ref().is_some_and(|m| m.done)
    }
    fn top_down(&self) -> Option<Arc<crate::oracle::env::TopDown>> {
        self.top_down.clone()
    }
    fn env_metrics(&self) -> BTreeMap<String, f64> {
        self.last.as_ref().map(|m| m.metrics.clone()).unwrap_or_default()
    }
}

/// The env command as an episode set's [`World`]. An env process serves one episode after
/// another (`reset` starts the next): at most one per worker thread is started, and one
/// that failed is never used again.
pub struct ExecWorld {
    spec: ExecSpec,
    /// `--on-env-error skip`: an episode the env fails in is a failed result, and the run
    /// goes on.
    keep_going: bool,
    idle: Idle,
}

impl ExecWorld {
    pub fn new(spec: ExecSpec, keep_going: bool) -> Self {
        ExecWorld { spec, keep_going, idle: Default::default() }
    }
}

impl World for ExecWorld {
    type Env = ExecEnv;
    fn keep_going(&self) -> bool {
        self.keep_going
    }
    fn open(&self, cfg: &RunConfig, spec: &EpisodeSpec) -> Result<(ExecEnv, Option<Arc<Scene>>), RunError> {
        let failed = |e: ExecError| RunError::Env { id: spec.id.clone(), source: EnvError::Failed(e.to_string()) };
        let env = ExecEnv::open(&self.spec, &spec.id, &self.idle).map_err(failed)?;
        if env.hello.camera != cfg.camera {
            let shown = |c: &CameraSpec| format!("{}×{} (HFOV {}°)", c.width, c.height, c.hfov_deg);
            return Err(failed(ExecError::OtherCamera {
                env: env.session.as_ref().map_or(String::new(), |s| s.name.clone()),
                served: shown(&env.hello.camera),
                configured: shown(&cfg.camera),
            }));
        }
        Ok((env, None))
    }
}
