//! histnav — zero-shot Object-Goal Navigation with a history-augmented VLM, built as a
//! deterministic record/replay research framework.
//!
//! The crate is laid out after the paper (`../shared/paper/`) and DESIGN.md:
//!
//! - [`core`] — the agent, pure: obstacle map, frontiers, value map (Eq. 1–3), action
//!   history and the oscillation fallback, goal approach, navigator, and the phase
//!   machine that ties them together. No I/O, no clocks, no threads, no platform libm.
//! - [`oracle`] — the boundary every nondeterministic answer crosses: the environment,
//!   the VLM, the detector and the segmenter, as traits, with their simulated
//!   implementations and the VLM reply parser.
//! - [`sim`] — the builtin, **simulated** procedural house world (RGB-D + semantics).
//! - [`eval`] — episode sets, ObjectNav metrics, the episode runner and result tables.
//! - [`trace`] — MCAP recording, bit-exact replay and divergence reports.
//! - [`viz`] — top-down pictures of houses and episodes.
//!
//! Everything a test needs is reachable from here; the binary is a thin clap front end.

pub mod core;
pub mod eval;
pub mod math;
pub mod oracle;
pub mod run;
pub mod sim;
pub mod task;
pub mod trace;
pub mod viz;

pub use crate::sim::category::RoomType;
pub use crate::task::{Action, Category};
