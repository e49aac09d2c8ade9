//! Learning: the PPO trainer of the pursuer ([`PpoTrainer`], [`ppo_loss`]), MAPPO for the goal
//! policies of CIHRL's kind ([`MappoTrainer`], [`mappo_loss`], `[mappo]`), generalised advantage
//! estimation ([`gae`]), the rollout buffer and the sampling pursuer ([`Rollout`], [`Sampler`]),
//! the `[ppo]` section ([`PpoConfig`]); and the value-decomposition side: the replay buffer, the
//! RMIX / VDN / weighted-VDN mixers and the learner shared by RMIX (roles as actions) and the CIHRL baseline
//! (goals as actions), with the `[rmix]` / `[cihrl]` sections ([`RmixConfig`]).
//!
//! Rank 7: uses `policy` (the agent networks and features), `nn` and `env`. The loops that run
//! episodes live in `runner` (they need the episode loop).

mod buffer;
mod config;
mod gae;
mod learner;
mod mappo;
mod mappo_config;
mod mixer;
mod ppo;
mod rmix_config;
mod rollout;
#[cfg(test)]
mod tests;

pub use buffer::{ReplayBatch, ReplayBuffer, Transition};
pub use config::PpoConfig;
pub use gae::{explained_variance, gae};
pub use learner::{QLearner, QStats, side_path};
pub use mappo::{MappoBatch, MappoEpisode, MappoLoss, MappoStats, MappoTrainer, mappo_loss};
pub use mappo_config::MappoConfig;
pub use mixer::{FinalBias, Mixer, MixerKind, MixerShape};
pub use ppo::{Batch, PpoLoss, PpoTrainer, UpdateStats, ppo_loss};
pub use rmix_config::RmixConfig;
pub use rollout::{Rollout, Sampler};
