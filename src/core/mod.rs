//! The agent core, pure (docs/ARCHITECTURE.md, "The call model" and "Determinism"): no
//! I/O, no clocks, no threads, no OS randomness, no hash-ordered containers,
//! transcendental math through `libm` only (`tests/suite/layers.rs` checks the names). One
//! paper concept per module.

pub mod agent;
pub mod approach;
pub mod depth_band;
pub mod frontier;
pub mod grid;
pub mod history;
pub mod navigator;
pub mod object_cloud;
pub mod obstacle_map;
pub mod planner;
pub mod prompt;
pub mod value_map;
pub mod verify_view;

pub use agent::{Agent, AgentConfig, Phase, Policy, StepRecord};
