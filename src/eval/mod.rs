//! Evaluation: episode sets, ObjectNav metrics, the episode runner and result tables.

pub mod config;
pub mod episodes;
pub mod failure;
pub mod metrics;
pub mod results;
pub mod shard;
pub mod table;
