//! The environment: [`SwarmEnv`] with observations o_i, the global state s, the reward
//! components, episode statistics and the pursuer seam.
//!
//! Rank 4: uses `world`, `dynamics` and `control`.

mod config;
mod episode_return;
mod observation;
mod pursuer;
mod reward;
mod swarm_env;

pub use config::{
    AgentSum, DangerTime, EnemyForm, EnvConfig, EpisodeConfig, EpisodeReturn, Navigation, RewardConfig,
    RewardWeights,
};
pub use episode_return::ReturnAccumulator;
pub use observation::{EpisodeInfo, Observation, PursuerSighting};
pub use pursuer::{GreedyPursuer, IdlePursuer, PursuerPolicy, PursuerView};
pub use reward::{
    RewardTerms, collision_penalty, collision_term, completion_term, enemy_term, enemy_term_of,
    lagged_formation, navigation_all_targets, navigation_all_targets_mean, navigation_own_goal,
};
pub use swarm_env::{StepOutcome, SwarmEnv};
