//! Parameters of the environment: episode timing and the reward.

use serde::{Deserialize, Serialize};

use crate::check::{Check, config_section, non_negative};
use crate::control::{ControlConfig, SafetyConfig};
use crate::dynamics::DynamicsConfig;
use crate::math::Real;
use crate::world::WorldConfig;

config_section! {
    /// The `[episode]` section.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct EpisodeConfig {
        /// Steps per episode.
        pub steps: usize = 1000 => int_in(1, 10_000_000),
        /// Steps between high-level decisions. Default (20 decisions per episode).
        pub decision_interval: usize = 50 => int_in(1, 10_000_000),
        /// Step length, in s.
        pub dt: Real = 0.1 => positive,
    }
}

config_section! {
    /// Weights of the reward components: R = -f F - n N + c C - e E - k K (all components >= 0).
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct RewardWeights {
        /// Formation weight omega_f.
        pub formation: Real = 15.0,
        /// Navigation weight omega_n.
        pub navigation: Real = 4.0,
        /// Completion weight omega_tc.
        pub completion: Real = 10.0,
        /// Enemy-interference weight omega_e.
        pub enemy: Real = 100.0,
        /// Collision weight omega_c.
        pub collision: Real = 100.0,
    }
}

/// What the navigation term N measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Navigation {
    /// CIHRL Eq. 16 read as a double sum: N = sum_i sum_{T active} kappa_T |p_i - p_T|, every
    /// agent to every active target.
    AllTargets,
    /// CIHRL Eq. 16 read with its target sum averaged: N = sum_i (1/|T|) sum_{T active} kappa_T
    /// |p_i - p_T|, every agent to the active targets on average.
    AllTargetsMean,
    /// N = sum_i kappa_{g_i} |p_i - p_{g_i}|, each agent to its own goal (inactive goals weigh
    /// `inactive_goal_urgency`). A goal near the agent makes it cheap whatever the targets are.
    OwnGoal,
}

/// What one agent adds to the enemy term E (CIHRL Eq. 20) at distance d from the pursuer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EnemyForm {
    /// max(enemy_radius - d, 0), in m: how deep inside the enemy radius.
    Depth,
    /// 1 if d < enemy_radius, else 0: whether it is in danger at all.
    Indicator,
}

/// How the agents' shares of a swarm term add up.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AgentSum {
    /// Summed over the agents.
    Sum,
    /// Averaged over the agents (the sum / N).
    Mean,
}

/// What the `danger_time` metric (CIHRL's E) reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DangerTime {
    /// Seconds per UAV within the enemy radius: threat_time / N.
    PerUav,
    /// Agent-seconds within the enemy radius summed over the swarm: threat_time itself.
    SwarmTotal,
}

/// How the per-step rewards of an episode add up to its return.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EpisodeReturn {
    /// The sum over the decision windows of each window's mean per-step reward (the papers'
    /// high-level return; with full windows, the per-step sum / `decision_interval`).
    WindowMean,
    /// The sum of every step's reward.
    StepSum,
}

config_section! {
    /// The `[reward]` section.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct RewardConfig {
        /// Component weights (the paper's table).
        pub weights: RewardWeights = RewardWeights::default(),
        /// E counts agents closer than this to the pursuer, in m (CIHRL Eq. 20); also the "in danger"
        /// radius of `threat_time`.
        pub enemy_radius: Real = 2.0 => positive,
        /// What an agent inside the enemy radius adds to E. Default (chosen against
        /// CIHRL's Table IV: docs/fidelity.md, "The calibration").
        pub enemy_form: EnemyForm = EnemyForm::Indicator,
        /// How E adds the agents up.
        pub enemy_agents: AgentSum = AgentSum::Mean,
        /// What `danger_time` reports. Default (CIHRL's Table VI is its Table IV / N in
        /// every column, E included).
        pub danger_time: DangerTime = DangerTime::SwarmTotal,
        /// The navigation term. Default (chosen against CIHRL's Table IV;
        /// `own-goal` can be won by choosing a goal near where the agent already is).
        pub navigation: Navigation = Navigation::AllTargetsMean,
        /// Urgency used by `own-goal` navigation for a goal that is not an active target. Default
        /// (heading for a non-target costs as much as the most urgent target; 0 would make it free).
        pub inactive_goal_urgency: Real = 1.0 => non_negative,
        /// Formation lag w_l of CIHRL Eq. 15, R_f(t) = -sum_k HD_k - w_l R_f(t-1): the step's
        /// formation term is F(t) = sum_k HD_k(t) - w_l F(t-1). In [0, 1); 0 = no lag.
        pub formation_lag: Real = 0.3 => float_in(0.0, 1.0, true),
        /// How the episode return (results' `reward` and components) sums the steps.
        pub episode_return: EpisodeReturn = EpisodeReturn::WindowMean,
    }
}

/// Everything [`crate::env::SwarmEnv`] needs.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EnvConfig {
    /// The world.
    pub world: WorldConfig,
    /// Episode timing.
    pub episode: EpisodeConfig,
    /// The mid layer's nominal controller.
    pub control: ControlConfig,
    /// The mid layer's safety filter.
    pub safety: SafetyConfig,
    /// The low layer.
    pub dynamics: DynamicsConfig,
    /// The reward.
    pub reward: RewardConfig,
}

impl EpisodeConfig {
    /// The first value outside its range (keys inside `[episode]`).
    pub fn check(&self) -> Check {
        self.check_fields()
    }
}

impl RewardConfig {
    /// The first value outside its range (keys inside `[reward]`).
    pub fn check(&self) -> Check {
        self.check_fields()?;
        let w = &self.weights;
        non_negative("weights.formation", w.formation)?;
        non_negative("weights.navigation", w.navigation)?;
        non_negative("weights.completion", w.completion)?;
        non_negative("weights.enemy", w.enemy)?;
        non_negative("weights.collision", w.collision)?;
        Ok(())
    }
}
