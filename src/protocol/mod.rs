//! The environment protocol (docs/env-protocol.md): how histnav drives a simulator in
//! another process. Length-prefixed msgpack messages over the child's stdin and stdout;
//! its stderr passes through as the environment's log.
//!
//! Roles: the **client** ([`crate::run::exec::ExecEnv`], `--sim exec:CMD`) sends
//! [`Request`]s and reads [`Reply`]s; the **server** ([`serve()`], `histnav sim-server`, or
//! any program in any language — `python/histnav_env`) answers them from an
//! [`crate::oracle::env::Env`] per episode. This module is I/O-free apart from
//! [`framing`], which reads and writes whole messages on any `Read`/`Write`.

pub mod framing;
pub mod messages;
pub mod pixels;
pub mod serve;
pub mod shared;

pub use framing::{read_message, write_message, FrameError, MAX_MESSAGE_BYTES};

/// Keeps freed frame-sized buffers in the process instead of returning them to the OS
/// after every message: each step allocates and frees several multi-megabyte buffers, and
/// glibc would otherwise map and unmap them (a page fault per 4 KB, every step). Called by
/// both ends of the protocol; elsewhere it changes nothing.
pub fn keep_large_buffers() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only tunes the allocator; it is called before any thread allocates.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 256 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 512 << 20);
    }
}
pub use messages::{EpisodeInfo, Hello, ObservationMsg, PoseMsg, Reply, Request, PROTOCOL_VERSION};
pub use serve::{serve, Served};
