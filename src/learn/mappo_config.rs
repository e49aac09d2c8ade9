//! The `[mappo]` section: how `rally train-mappo` trains the high-level goal policies of CIHRL's
//! kind, plain MAPPO (`method = "mappo"`) and MAPPO with learned consensus messages
//! (`method = "cihrl-consensus"`). Defaults are CIHRL's (TNNLS 2025, its hyper-parameter table):
//! gamma 0.8, clip 0.2, GAE lambda 0.95, 15 epochs, hidden 128, message dimension 64; the learning
//! rate, value clipping and reward scale are this budget's (their docs say why).
//! Time is counted in decision steps: one sample is one agent at one high-level decision.

use serde::{Deserialize, Serialize};

use crate::check::{Check, config_section, fail, float_in, int_in, non_negative, positive};
use crate::policy::MappoMethod;

config_section! {
    /// MAPPO hyper-parameters (names as in the MAPPO reference implementation where they exist).
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct MappoConfig {
        /// "mappo" (shared actor over o_i, centralised critic over s) or "cihrl-consensus" (the same
        /// plus a 64-d message every agent broadcasts and its neighbours pool, trained jointly with a
        /// consensus head that infers the neighbours' anchor choices).
        pub method: MappoMethod = MappoMethod::Mappo,
        /// Updates to train for (`--updates` overrides).
        pub updates: usize = 300,
        /// Episodes per update, run in parallel.
        pub episodes_per_update: usize = 8,
        /// Rollout threads, 0 = one per core (`RAYON_NUM_THREADS` is respected).
        pub jobs: usize = 0,
        /// Passes over each rollout (CIHRL: 15).
        pub epochs: usize = 15,
        /// Decision steps (each with every agent) per gradient step.
        pub minibatch: usize = 80,
        /// Adam learning rate. Default (CIHRL: 1e-4, for millions of steps; at 1e-4 and this
        /// budget the greedy policy was still below random goals after 100 updates).
        pub lr: f64 = 5e-4,
        /// Discount per decision step (CIHRL: 0.8).
        pub gamma: f64 = 0.8,
        /// GAE lambda.
        pub gae_lambda: f64 = 0.95,
        /// Clip range of the probability ratio.
        pub clip: f64 = 0.2,
        /// Clip range of the value change per update, in scaled reward units; 0 = none. Default
        /// (no value normalisation here: clipped at 0.2, the critic trails returns of -10 for hundreds
        /// of updates).
        pub value_clip: f64 = 0.0,
        /// Weight of the value loss.
        pub vf_coef: f64 = 0.5,
        /// Weight of the entropy bonus.
        pub ent_coef: f64 = 0.01,
        /// Weight of the consensus loss (cihrl-consensus only).
        pub consensus_coef: f64 = 0.1,
        /// Global gradient-norm clip; 0 = off. Default (MAPPO's).
        pub max_grad_norm: f64 = 10.0,
        /// Rewards are multiplied by this before training (the returns reported are unscaled).
        ///
        pub reward_scale: f64 = 0.01,
        /// Hidden widths of the actor, the critic and the message encoder (CIHRL: 128).
        pub hidden: Vec<usize> = vec![128, 128],
        /// Width of the consensus messages (CIHRL: 64).
        pub message_dim: usize = 64,
        /// Updates between greedy tests on the fixed test seeds (each writes a checkpoint).
        pub test_interval: usize = 10,
        /// Test episodes.
        pub test_episodes: usize = 16,
    }
}

impl MappoConfig {
    /// The first value outside its range (keys inside `[mappo]`).
    pub fn check(&self) -> Check {
        int_in("updates", self.updates, 1, 1 << 30)?;
        int_in("episodes_per_update", self.episodes_per_update, 1, 4096)?;
        int_in("jobs", self.jobs, 0, 1024)?;
        int_in("epochs", self.epochs, 1, 1000)?;
        int_in("minibatch", self.minibatch, 1, 1 << 24)?;
        positive("lr", self.lr)?;
        float_in("gamma", self.gamma, 0.0, 1.0, false)?;
        float_in("gae_lambda", self.gae_lambda, 0.0, 1.0, false)?;
        if !(self.clip > 0.0 && self.clip < 1.0) {
            fail("clip", self.clip, "in (0, 1)")?;
        }
        non_negative("value_clip", self.value_clip)?;
        non_negative("vf_coef", self.vf_coef)?;
        non_negative("ent_coef", self.ent_coef)?;
        non_negative("consensus_coef", self.consensus_coef)?;
        non_negative("max_grad_norm", self.max_grad_norm)?;
        positive("reward_scale", self.reward_scale)?;
        if self.hidden.is_empty() || self.hidden.iter().any(|&w| !(1..=4096).contains(&w)) {
            fail("hidden", format!("{:?}", self.hidden), "a non-empty list of widths in [1, 4096]")?;
        }
        int_in("message_dim", self.message_dim, 1, 4096)?;
        int_in("test_interval", self.test_interval, 1, 1 << 30)?;
        int_in("test_episodes", self.test_episodes, 1, 1 << 20)
    }
}
