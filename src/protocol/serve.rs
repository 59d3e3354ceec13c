//! The server side: answers the protocol's requests from an [`Env`] per episode. Any
//! world that can open an episode by id serves through it (`histnav sim-server` serves the
//! builtin houses).

use crate::oracle::env::{Env, Observation};
use crate::protocol::framing::{read_message, write_message, FrameError};
use crate::protocol::messages::{EpisodeInfo, Hello, Numbered, ObservationRef, PoseMsg, Reply, Request, PROTOCOL_VERSION};
use crate::protocol::pixels::le_bytes;
use crate::protocol::shared::FrameFile;
use crate::task::Action;
use std::io::{Read, Write};

/// An episode the world does not have: the id asked for, and the set it was looked up in.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("no episode `{id}` in {set}")]
pub struct NoSuchEpisode {
    pub id: String,
    pub set: String,
}

/// A world the server answers from.
pub trait Served {
    fn hello(&self) -> Hello;
    fn episodes(&self) -> Vec<EpisodeInfo>;
    /// The environment of one episode, ready to reset.
    fn open(&mut self, episode_id: &str) -> Result<Box<dyn Env>, NoSuchEpisode>;
    /// The step limit the env ends episodes at.
    fn max_steps(&self) -> u32;
}

/// The observation as the protocol carries it, its pixels borrowed from the frame — or
/// written into the shared frames file, when the client gave one.
pub fn observation_ref<'a>(
    obs: &'a Observation,
    done: bool,
    env: &dyn Env,
    frames: Option<&mut FrameFile>,
) -> Result<ObservationRef<'a>, crate::protocol::shared::SharedFramesError> {
    let f = &obs.frame;
    let mut o = ObservationRef {
        kind: "observation".into(),
        step: obs.step,
        width: f.width,
        height: f.height,
        rgb: std::borrow::Cow::Borrowed(&f.rgb),
        depth: le_bytes(&f.depth),
        pose: PoseMsg { x: obs.odometry.x, y: obs.odometry.y, yaw: obs.odometry.yaw },
        semantic: f.semantic.as_deref().map(le_bytes).unwrap_or_default(),
        collided: false,
        done,
        measures: done.then(|| env.measures()),
        metrics: if done { env.env_metrics() } else { Default::default() },
        shared: None,
        seq: None,
        top_down: if obs.step == 0 { env.top_down().map(|t| (*t).clone()) } else { None },
    };
    if let Some(file) = frames {
        o.shared = Some(file.write(f)?);
        (o.rgb, o.depth, o.semantic) = Default::default();
    }
    Ok(o)
}

/// Serves requests from `input` until `close` or the end of the stream; replies on
/// `output`. Everything that goes wrong with one request is an `error` reply; only a
/// broken stream ends the loop with an error.
pub fn serve(world: &mut dyn Served, mut input: impl Read, mut output: impl Write) -> Result<(), FrameError> {
    let mut env: Option<Box<dyn Env>> = None;
    let mut over = false;
    let mut frames: Option<FrameFile> = None;
    loop {
        // Every reply echoes its request's seq (protocol 2), so the client pairs them.
        let (seq, req) = match read_message::<Numbered<Request>>(&mut input) {
            Ok(r) => (r.seq, r.body),
            Err(FrameError::Closed { at_boundary: true, .. }) => return Ok(()),
            Err(FrameError::Decode(e)) => {
                write_message(&mut output, &Reply::Error { message: format!("not a request of protocol {PROTOCOL_VERSION}: {e}") })?;
                continue;
            }
            Err(e) => return Err(e),
        };
        let reply = match req {
            Request::Hello { protocol } if protocol != PROTOCOL_VERSION => {
                Reply::Error { message: format!("this env speaks protocol {PROTOCOL_VERSION}, the client {protocol}") }
            }
            // This loop writes frames into a shared file when the client offers one.
            Request::Hello { .. } => Reply::Hello(Hello { shared_frames: true, ..world.hello() }),
            Request::Frames { path, bytes } => match FrameFile::open(std::path::Path::new(&path), bytes) {
                Ok(f) => {
                    frames = Some(f);
                    Reply::Ready
                }
                Err(e) => Reply::Error { message: format!("cannot map the frames file {path}: {e}") },
            },
            Request::Episodes => Reply::Episodes { episodes: world.episodes() },
            Request::Reset { episode_id } => match world.open(&episode_id) {
                Ok(mut e) => match e.reset() {
                    Ok(obs) => match observation_ref(&obs, false, e.as_ref(), frames.as_mut()) {
                        Ok(o) => {
                            over = false;
                            write_message(&mut output, &ObservationRef { seq, ..o })?;
                            env = Some(e);
                            continue;
                        }
                        Err(e) => Reply::Error { message: e.to_string() },
                    },
                    Err(err) => Reply::Error { message: format!("reset {episode_id}: {err}") },
                },
                Err(e) => Reply::Error { message: e.to_string() },
            },
            Request::Step { action } => match env.as_mut() {
                None => Reply::Error { message: "step before reset".into() },
                Some(_) if over => Reply::Error { message: "the episode is over".into() },
                Some(e) => match e.step(action) {
                    Ok(obs) => {
                        over = action == Action::Stop || obs.step >= world.max_steps();
                        match observation_ref(&obs, over, e.as_ref(), frames.as_mut()) {
                            Ok(o) => {
                                write_message(&mut output, &ObservationRef { seq, ..o })?;
                                continue;
                            }
                            Err(e) => Reply::Error { message: e.to_string() },
                        }
                    }
                    Err(err) => Reply::Error { message: err.to_string() },
                },
            },
            Request::Close => {
                write_message(&mut output, &Numbered { seq, body: Reply::Bye })?;
                return Ok(());
            }
        };
        write_message(&mut output, &Numbered { seq, body: reply })?;
    }
}
