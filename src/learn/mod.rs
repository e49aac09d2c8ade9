//! Learning: the PPO trainer of the pursuer ([`PpoTrainer`], [`ppo_loss`]), generalised advantage
//! estimation ([`gae`]), the rollout buffer and the sampling pursuer ([`Rollout`], [`Sampler`]),
//! and the `[ppo]` section ([`PpoConfig`]).
//!
//! Rank 7: uses `policy`, `nn` and `env`. The episodes are run by `runner` (the episode loop).

mod config;
mod gae;
mod ppo;
mod rollout;

pub use config::PpoConfig;
pub use gae::{explained_variance, gae};
pub use ppo::{Batch, PpoLoss, PpoTrainer, UpdateStats, ppo_loss};
pub use rollout::{Rollout, Sampler};
