//! Typed, layered configuration: the root [`Config`] gathers every module's `XxxConfig`.
//!
//! Layers, later wins: built-in defaults (= `configs/default.toml`) <- scenario file <-
//! `--config FILE`... <- `--set key.path=value` <- sugar flags (`--agents`, `--seed`, `--episodes`).
//!
//! - `layers`: [`Layers`], [`resolve`], provenance, the built-in scenarios;
//! - `validate`: [`Config::validate`], the allowed range of every value;
//! - `error`: [`ConfigError`], one line per error, naming file, line and key;
//! - `run`: the sections of the commands themselves, [`EvalConfig`] and [`CollectConfig`].
//!
//! [`Config::first_difference`] names the first key (sorted order) at which two configs differ,
//! both values as TOML, so a refusal (`--resume` with other flags) can say what differs.

mod error;
mod layers;
mod run;
mod validate;

pub use error::ConfigError;
use layers::to_table;
pub use layers::{
    DEFAULT_LAYER, Layers, Resolved, Sugar, parse_set, resolve, resolve_traced, scenario_names, scenario_text,
};
pub use run::{CollectConfig, EvalConfig, MAX_EPISODES, MAX_JOBS};
pub use validate::MAX_AGENTS;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use toml::{Table, Value};

use crate::control::{ControlConfig, SafetyConfig};
use crate::dynamics::DynamicsConfig;
use crate::env::{EnvConfig, EpisodeConfig, RewardConfig};
use crate::learn::MappoConfig;
use crate::learn::PpoConfig;
use crate::learn::RmixConfig;
use crate::llm::LlmConfig;
use crate::policy::{PolicyConfig, QNetConfig};
use crate::record::RecordConfig;
use crate::sft::SftConfig;
use crate::sitl::SitlConfig;
use crate::world::{
    ArenaConfig, CommConfig, ObstacleConfig, PursuerConfig, SensorConfig, TargetConfig, UavConfig,
    WorldConfig,
};

/// The whole resolved configuration of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
    /// The MAPPO goal-policy trainer (`rally train-mappo`: `mappo`, `cihrl-consensus`).
    pub mappo: MappoConfig,
    /// `rally sitl`: the MAVLink vehicles and PX4's offboard timings.
    pub sitl: SitlConfig,
}

impl Default for Config {
    /// Every section at its default, except that `[rmix.agent]` reads no messages
    /// ([`QNetConfig::roles_default`]) while `[cihrl.agent]` does.
    fn default() -> Self {
        Self {
            seed: 0,
            episode: EpisodeConfig::default(),
            arena: ArenaConfig::default(),
            uav: UavConfig::default(),
            pursuer: PursuerConfig::default(),
            obstacles: ObstacleConfig::default(),
            targets: TargetConfig::default(),
            sensors: SensorConfig::default(),
            comm: CommConfig::default(),
            control: ControlConfig::default(),
            safety: SafetyConfig::default(),
            dynamics: DynamicsConfig::default(),
            reward: RewardConfig::default(),
            policy: PolicyConfig::default(),
            llm: LlmConfig::default(),
            eval: EvalConfig::default(),
            record: RecordConfig::default(),
            collect: CollectConfig::default(),
            sft: SftConfig::default(),
            ppo: PpoConfig::default(),
            rmix: RmixConfig { agent: QNetConfig::roles_default(), ..RmixConfig::default() },
            cihrl: RmixConfig::default(),
            mappo: MappoConfig::default(),
            sitl: SitlConfig::default(),
        }
    }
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
            format!("# cannot serialize the config: {}\n", crate::check::one_line(&e.to_string()))
        })
    }

    /// The config hash: the first 16 hex digits of the SHA-256 of [`Config::to_toml_string`].
    pub fn hash(&self) -> String {
        let digest = Sha256::digest(self.to_toml_string().as_bytes());
        digest.iter().take(8).map(|b| format!("{b:02x}")).collect()
    }

    /// The hash that identifies what an evaluation computes (`results.json`'s `config_hash`):
    /// [`Config::hash`] with `eval.jobs` = 0 and the `[record]`, `[collect]`, `[sft]` and `[sitl]`
    /// sections at their defaults (none changes a result).
    pub fn results_hash(&self) -> String {
        let mut c = self.clone();
        c.eval.jobs = 0;
        c.record = RecordConfig::default();
        // Collection prices and the export's Check do not change what an episode computes either,
        c.collect = CollectConfig::default();
        c.sft = SftConfig::default();
        // nor does where the SITL vehicles are.
        c.sitl = SitlConfig::default();
        c.hash()
    }

    /// The first key (dotted path, e.g. `episode.steps`) whose value differs between `self` and
    /// `other`, with `self`'s value and `other`'s, each rendered as TOML; `None` when they are equal.
    pub fn first_difference(&self, other: &Config) -> Option<(String, String, String)> {
        table_difference(&to_table(self), &to_table(other), "")
    }
}

/// How a key that one side does not have is shown.
const UNSET: &str = "(unset)";

/// The first difference between two tables under `prefix` (keys in sorted order).
fn table_difference(a: &Table, b: &Table, prefix: &str) -> Option<(String, String, String)> {
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter().find_map(|key| {
        let path = if prefix.is_empty() { key.clone() } else { format!("{prefix}.{key}") };
        match (a.get(key), b.get(key)) {
            (Some(Value::Table(x)), Some(Value::Table(y))) => table_difference(x, y, &path),
            (Some(x), Some(y)) if x == y => None,
            (x, y) => Some((path, render(x), render(y))),
        }
    })
}

/// A value as TOML (inline form for tables and arrays), or `(unset)`.
fn render(v: Option<&Value>) -> String {
    match v {
        None => UNSET.to_string(),
        Some(v) => v.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn defaults() -> Config {
        Config::default()
    }

    #[test]
    fn equal_configs_have_no_difference() {
        assert_eq!(defaults().first_difference(&defaults()), None);
        let mut a = defaults();
        a.uav.count = 11;
        assert_eq!(a.first_difference(&a.clone()), None);
    }

    #[test]
    fn a_nested_key_is_named_by_its_dotted_path_with_both_values() {
        let mut a = defaults();
        a.episode.steps = 1000;
        let mut b = a.clone();
        b.episode.steps = 200;
        assert_eq!(
            a.first_difference(&b),
            Some(("episode.steps".to_string(), "1000".to_string(), "200".to_string()))
        );
    }

    #[test]
    fn strings_and_lists_are_shown_as_toml() {
        let a = defaults();
        let mut b = defaults();
        b.llm.model = "other-model".into();
        let (key, x, y) = a.first_difference(&b).unwrap();
        assert_eq!(key, "llm.model");
        assert_eq!(y, "\"other-model\"");
        assert_eq!(x, format!("\"{}\"", a.llm.model));
        let mut c = defaults();
        c.llm.endpoints = vec!["http://127.0.0.1:1/v1".into()];
        let (key, _, y) = a.first_difference(&c).unwrap();
        assert_eq!((key.as_str(), y.as_str()), ("llm.endpoints", "[\"http://127.0.0.1:1/v1\"]"));
    }

    #[test]
    fn the_first_difference_in_sorted_key_order_is_named() {
        let a = defaults();
        let mut b = defaults();
        b.uav.count = a.uav.count + 1;
        b.episode.steps = a.episode.steps + 1;
        b.seed = a.seed + 1;
        // `episode` sorts before `seed` and `uav`.
        assert_eq!(a.first_difference(&b).unwrap().0, "episode.steps");
        // The difference is symmetric in the key, the values swap.
        let (k1, x1, y1) = a.first_difference(&b).unwrap();
        let (k2, x2, y2) = b.first_difference(&a).unwrap();
        assert_eq!((k1, x1, y1), (k2, y2, x2));
    }

    #[test]
    fn a_key_only_one_side_has_shows_as_unset() {
        let a = Table::new();
        let mut b = Table::new();
        b.insert("x".into(), Value::Integer(3));
        assert_eq!(table_difference(&a, &b, "s"), Some(("s.x".into(), UNSET.into(), "3".into())));
    }
}
