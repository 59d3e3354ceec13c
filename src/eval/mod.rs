//! Evaluation: episode sets, ObjectNav metrics, results and the files that hold them
//! (sealed, bound to their run by fingerprint), shards and result tables.

pub mod config;
pub mod episodes;
pub mod failure;
pub mod fingerprint;
pub mod metrics;
pub mod results;
pub mod results_file;
pub mod sealed;
pub mod shard;
pub mod shard_results;
pub mod table;
