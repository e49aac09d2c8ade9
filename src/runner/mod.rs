//! Runs episodes: the hierarchical loop, parallel evaluation, statistics and run directories.
//!
//! Rank 8: uses everything above it.

mod config;

pub use config::EvalConfig;
