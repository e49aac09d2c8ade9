//! Runs episodes: the hierarchical loop, parallel evaluation, statistics and run directories.
//!
//! Rank 8: uses everything above it.

mod config;
mod episode;

pub use config::EvalConfig;
pub use episode::{EpisodeObserver, EpisodeResult, make_pursuer, run_episode};
