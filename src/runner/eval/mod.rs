//! Evaluation: episodes of one resolved config on a worker pool ([`evaluate`]), what its
//! `results.json` holds ([`report`]), sharding a run over batch jobs and merging the shards
//! ([`shard`]), the statistics of every table ([`stats`]) and the run-dependent metric rows of an
//! LLM evaluation ([`run_metrics`]).
//!
//! Imports the runner's `run` only.

pub mod evaluate;
pub mod report;
pub mod run_metrics;
pub mod shard;
pub mod stats;
