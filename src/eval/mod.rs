//! Evaluation: episode sets, ObjectNav metrics, the episode runner and result tables.

pub mod episodes;
pub mod metrics;
pub mod runner;
pub mod shard;
pub mod table;
