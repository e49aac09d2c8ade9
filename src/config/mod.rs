//! Typed, layered configuration: the root [`Config`] gathers every module's `XxxConfig`.
//!
//! Layers, later wins: built-in defaults (= `configs/default.toml`) <- scenario file <-
//! `--config FILE`... <- `--set key.path=value` <- sugar flags (`--agents`, `--seed`, `--episodes`).

use serde::{Deserialize, Serialize};

use crate::control::ControlConfig;
use crate::dynamics::DynamicsConfig;
use crate::env::{EnvConfig, EpisodeConfig, RewardConfig};
use crate::policy::PolicyConfig;
use crate::runner::EvalConfig;
use crate::world::{
    ArenaConfig, CommConfig, ObstacleConfig, PursuerConfig, SensorConfig, TargetConfig, UavConfig, WorldConfig,
};

/// The whole resolved configuration of a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Base seed; episode k of a run uses seed `seed + k`. Default 0.
    pub seed: u64,
    /// Episode length and decision interval.
    pub episode: EpisodeConfig,
    /// Arena size.
    pub arena: ArenaConfig,
    /// The swarm.
    pub uav: UavConfig,
    /// The pursuer.
    pub pursuer: PursuerConfig,
    /// Obstacles.
    pub obstacles: ObstacleConfig,
    /// Target grid and urgency.
    pub targets: TargetConfig,
    /// Sensors.
    pub sensors: SensorConfig,
    /// Communication.
    pub comm: CommConfig,
    /// Mid layer.
    pub control: ControlConfig,
    /// Low layer.
    pub dynamics: DynamicsConfig,
    /// Reward.
    pub reward: RewardConfig,
    /// High-level policy.
    pub policy: PolicyConfig,
    /// Evaluation.
    pub eval: EvalConfig,
}

impl Config {
    /// The environment's part of the configuration.
    pub fn env(&self) -> EnvConfig {
        EnvConfig {
            world: WorldConfig {
                arena: self.arena.clone(),
                uav: self.uav.clone(),
                pursuer: self.pursuer.clone(),
                obstacles: self.obstacles.clone(),
                targets: self.targets.clone(),
                sensors: self.sensors.clone(),
                comm: self.comm.clone(),
            },
            episode: self.episode.clone(),
            control: self.control.clone(),
            dynamics: self.dynamics.clone(),
            reward: self.reward.clone(),
        }
    }
}
