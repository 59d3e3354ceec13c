//! histnav's integration tests, one binary: each file here tests one area end to end, most
//! through the `histnav` binary Cargo builds beside them.
//!
//! One binary, not one per file: every test binary links the whole crate and its
//! dependencies, and thirteen of them were a good part of a fresh `cargo test` on two
//! cores. `tests/alloc.rs` and `tests/fuzz.rs` stay binaries of their own: each counts the
//! process's heap with its own global allocator, which other tests running beside them in
//! one process would disturb.
//!
//! Run one area with `cargo test --test suite cli::` (a module's name is a filter), the
//! ONNX tests with `cargo test --test suite onnx:: -- --ignored`.
#![allow(clippy::disallowed_methods, reason = "tests time timeouts and retries of live calls: the clock is what they check")]

#[path = "../common/mod.rs"]
mod common;

mod cli;
mod determinism;
mod env_protocol;
mod eval;
mod golden;
mod http_vlm;
mod layers;
mod onnx;
mod parse_corpus;
mod resume;
mod seeing;
mod setup;
mod sim;
mod speed_compare;
mod trace;
mod vlfm_reference;
