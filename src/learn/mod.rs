//! Learning: replay buffers, the RMIX / VDN mixers, and the value-decomposition learner shared by
//! RMIX (roles as actions) and the CIHRL baseline (goals as actions).
//!
//! Rank 7: uses `policy` (the agent network and its features), `nn` and `env`. The loops that run
//! episodes to fill the buffer live in `runner` (they need the episode loop).

mod buffer;
mod config;
mod learner;
mod mixer;
#[cfg(test)]
mod tests;

pub use buffer::{Batch, ReplayBuffer, Transition};
pub use config::RmixConfig;
pub use learner::{QLearner, UpdateStats, side_path};
pub use mixer::{Mixer, MixerKind, MixerShape};
