//! The `[ppo]` section: how `rally train-pursuer` trains the PPO pursuer, with the pursuer's
//! network shape (`[ppo.net]`) and training reward (`[ppo.reward]`).

use serde::{Deserialize, Serialize};

use crate::check::{Check, config_section, fail, float_in, int_in, non_negative, positive};
use crate::policy::{PursuerNetConfig, PursuerRewardConfig};

config_section! {
    /// PPO hyper-parameters (key names as in CleanRL / pymarl where they exist).
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct PpoConfig {
        /// Environment steps to train for (`--steps` overrides). Default (the shipped checkpoint).
        pub steps: usize = 640_000 => int_in(1, 1 << 40),
        /// Episodes per update, run in parallel; one update sees `envs x episode.steps` steps.
        pub envs: usize = 4 => int_in(1, 4096),
        /// Rollout threads, 0 = one per core (`RAYON_NUM_THREADS` is respected).
        pub jobs: usize = 0 => int_in(0, 1024),
        /// Passes over each rollout.
        pub epochs: usize = 4 => int_in(1, 1000),
        /// Samples per gradient step.
        pub minibatch: usize = 1000 => int_in(1, 1 << 24),
        /// Adam learning rate.
        pub lr: f64 = 3e-4 => positive,
        /// Discount gamma.
        pub gamma: f64 = 0.99 => float_in(0.0, 1.0, false),
        /// GAE lambda.
        pub gae_lambda: f64 = 0.95 => float_in(0.0, 1.0, false),
        /// Clip range epsilon of the probability ratio.
        pub clip: f64 = 0.2,
        /// Clip range of the value change per update, in reward units; 0 = no value clipping.
        pub value_clip: f64 = 1.0 => non_negative,
        /// Weight of the value loss.
        pub vf_coef: f64 = 0.5 => non_negative,
        /// Weight of the entropy bonus. Default (the log std is learned; the bonus is optional).
        pub ent_coef: f64 = 0.0 => non_negative,
        /// Global gradient-norm clip; 0 = off.
        pub max_grad_norm: f64 = 0.5 => non_negative,
        /// Write the checkpoint (weights, optimiser, metrics) every this many updates.
        pub checkpoint_every: usize = 10 => int_in(1, 1 << 30),
        /// Training episode j (0, 1, ...) uses seed `seed + seed_offset + j`, far from evaluation seeds.
        pub seed_offset: u64 = 1_000_000,
        /// The pursuer's observation and networks.
        pub net: PursuerNetConfig = PursuerNetConfig::default(),
        /// The pursuer's training reward.
        pub reward: PursuerRewardConfig = PursuerRewardConfig::default(),
    }
}

impl PpoConfig {
    /// The first value outside its range (keys inside `[ppo]`).
    pub fn check(&self) -> Check {
        self.check_fields()?;
        if !(self.clip > 0.0 && self.clip < 1.0) {
            fail("clip", self.clip, "in (0, 1)")?;
        }
        let n = &self.net;
        int_in("net.neighbours", n.neighbours, 0, 64)?;
        int_in("net.rays", n.rays, 0, 64)?;
        positive("net.ray_range", n.ray_range)?;
        if n.hidden.is_empty() || n.hidden.iter().any(|&w| !(1..=4096).contains(&w)) {
            fail("net.hidden", format!("{:?}", n.hidden), "a non-empty list of widths in [1, 4096]")?;
        }
        float_in("net.init_log_std", n.init_log_std as f64, -10.0, 2.0, false)?;
        let rw = &self.reward;
        non_negative("reward.progress", rw.progress)?;
        non_negative("reward.near_bonus", rw.near_bonus)?;
        positive("reward.near_radius", rw.near_radius)?;
        non_negative("reward.contact_penalty", rw.contact_penalty)?;
        non_negative("reward.contact_gap", rw.contact_gap)
    }
}
