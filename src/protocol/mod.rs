//! The environment protocol (docs/env-protocol.md): how histnav drives a simulator in
//! another process. Length-prefixed msgpack messages over the child's stdin and stdout;
//! its stderr passes through as the environment's log.
//!
//! Roles: the **client** ([`crate::run::exec::ExecEnv`], `--sim exec:CMD`) sends
//! [`Request`]s and reads [`Reply`]s; the **server** ([`serve`], `histnav sim-server`, or
//! any program in any language — `python/histnav_env`) answers them from an
//! [`crate::oracle::env::Env`] per episode. This module is I/O-free apart from
//! [`framing`], which reads and writes whole messages on any `Read`/`Write`.

pub mod framing;
pub mod messages;
pub mod serve;

pub use framing::{read_message, write_message, FrameError, MAX_MESSAGE_BYTES};
pub use messages::{EpisodeInfo, Hello, ObservationMsg, PoseMsg, Reply, Request, PROTOCOL_VERSION};
pub use serve::{serve, Served};
