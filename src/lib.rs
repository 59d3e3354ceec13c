//! histnav — zero-shot Object-Goal Navigation with a history-augmented VLM (Habibpour &
//! Afghah, *History-Augmented Vision-Language Models for Frontier-Based Zero-Shot Object
//! Navigation*), built as a deterministic record/replay research framework.
//!
//! The roles, and how they call each other (docs/ARCHITECTURE.md has the layer table,
//! enforced by `tests/suite/layers.rs`):
//!
//! - [`request`] is an evaluation as one call: a [`request::RunRequest`] is checked and
//!   prepared (everything that can fail before the first episode), then run policy by
//!   policy over [`run::set`], journaled, and its results files written. `histnav run`
//!   is this, behind argument parsing.
//! - [`run`] drives episodes. [`run::drive()`] steps a [`core::Agent`] against any
//!   [`oracle::env::Env`] and an [`oracle::Oracles`] bundle; recording, replay and fill
//!   are the same drive with other [`oracle::layer::Layer`]s around the oracles and
//!   another env ([`run::record`], [`run::replay`]); [`run::set`] runs a set in parallel.
//! - [`core`] is the agent, pure: each [`core::Agent::step`] takes one observation and
//!   asks the oracles it is lent, in the paper's stages (maps, VLM direction scores onto
//!   the value map, detection and verification, planning, exploration with the history
//!   fallback or the approach), and returns a [`core::StepRecord`] with its hash link.
//! - [`oracle`] is the boundary every nondeterministic answer crosses: the traits, the
//!   request keys and divergences, the layer middleware, the live HTTP VLM and ONNX
//!   models. [`sim`] is the builtin **simulated** world and the **simulated** oracles.
//! - [`trace`] is the MCAP format (writer, reader by tier, inspect, diff); [`eval`] holds
//!   the data a run is configured with and produces (episode sets, results, metrics,
//!   tables); [`viz`] draws houses and episodes. [`task`] and [`math`] lie below all.
//!
//! Everything a test needs is reachable from here; the binary is a clap front end that
//! parses arguments, calls these and prints.

pub mod core;
pub mod eval;
pub mod math;
pub mod oracle;
pub mod protocol;
pub mod request;
pub mod run;
pub mod sim;
pub mod task;
pub mod trace;
pub mod viz;

pub use crate::sim::category::RoomType;
pub use crate::task::{Action, Category};
