//! The agent core, pure (DESIGN.md §1–2): no I/O, no clocks, no threads, no OS
//! randomness, no hash-ordered containers, transcendental math through `libm` only.
//! One paper concept per module.

pub mod agent;
pub mod approach;
pub mod depth_band;
pub mod frontier;
pub mod grid;
pub mod history;
pub mod navigator;
pub mod obstacle_map;
pub mod planner;
pub mod prompt;
pub mod value_map;

pub use agent::{Agent, AgentConfig, Phase, Policy, StepRecord};
