//! Typed, layered configuration: the root [`Config`] gathers every module's `XxxConfig`.
//!
//! Layers, later wins: built-in defaults (= `configs/default.toml`) <- scenario file <-
//! `--config FILE`... <- `--set key.path=value` <- sugar flags (`--agents`, `--seed`, `--episodes`).
//!
//! - `layers`: [`Layers`], [`resolve`], provenance, the built-in scenarios;
//! - `validate`: [`Config::validate`], the allowed range of every value;
//! - `error`: [`ConfigError`], one line per error, naming file, line and key;
//! - `run`: the sections of the commands themselves, [`EvalConfig`] and [`CollectConfig`].

mod error;
mod layers;
mod run;
mod validate;

pub use error::ConfigError;
pub use layers::{
    DEFAULT_LAYER, Layers, Resolved, Sugar, parse_set, resolve, resolve_traced, scenario_names, scenario_text,
};
pub use run::{CollectConfig, EvalConfig};
pub use validate::MAX_AGENTS;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::control::{ControlConfig, SafetyConfig};
use crate::dynamics::DynamicsConfig;
use crate::env::{EnvConfig, EpisodeConfig, RewardConfig};
use crate::learn::PpoConfig;
use crate::learn::RmixConfig;
use crate::llm::LlmConfig;
use crate::policy::PolicyConfig;
use crate::record::RecordConfig;
use crate::sft::SftConfig;
use crate::world::{
    ArenaConfig, CommConfig, ObstacleConfig, PursuerConfig, SensorConfig, TargetConfig, UavConfig,
    WorldConfig,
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
    /// Mid layer: CBF-QP safety filter.
    pub safety: SafetyConfig,
    /// Low layer.
    pub dynamics: DynamicsConfig,
    /// Reward.
    pub reward: RewardConfig,
    /// High-level policy.
    pub policy: PolicyConfig,
    /// LLM backend of the LLM policies.
    pub llm: LlmConfig,
    /// Evaluation.
    pub eval: EvalConfig,
    /// Episode logs (MCAP).
    pub record: RecordConfig,
    /// `rally collect-gpt`: the teacher's prices.
    pub collect: CollectConfig,
    /// `rally export-sft`: the Check score.
    pub sft: SftConfig,
    /// PPO training of the pursuer (`rally train-pursuer`).
    pub ppo: PpoConfig,
    /// The RMIX role-network trainer (`rally train-rmix`).
    pub rmix: RmixConfig,
    /// The CIHRL baseline's trainer (`rally train-cihrl`): the same keys, goals as actions.
    pub cihrl: RmixConfig,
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
            safety: self.safety.clone(),
            dynamics: self.dynamics.clone(),
            reward: self.reward.clone(),
        }
    }
}

/// `configs/default.toml`: every key at its default, with a comment per key (a test asserts it
/// equals [`Config::default()`] and spells out every key).
pub const DEFAULT_TOML: &str = include_str!("../../configs/default.toml");

impl Config {
    /// The configuration as TOML text; `toml::from_str` of it gives `self` back.
    ///
    /// Only a config that cannot be TOML (an integer above 2^63 - 1, which [`Config::validate`]
    /// rejects) gives a one-line `# cannot serialize ...` comment instead.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| {
            format!("# cannot serialize the config: {}\n", error::one_line(&e.to_string()))
        })
    }

    /// The config hash: the first 16 hex digits of the SHA-256 of [`Config::to_toml_string`].
    pub fn hash(&self) -> String {
        let digest = Sha256::digest(self.to_toml_string().as_bytes());
        digest.iter().take(8).map(|b| format!("{b:02x}")).collect()
    }
}
