//! The `[mappo]` section: how `rally train-mappo` trains the high-level goal policies of CIHRL's
//! kind, plain MAPPO (`method = "mappo"`) and MAPPO with learned consensus messages
//! (`method = "cihrl-consensus"`). Defaults are CIHRL's (TNNLS 2025, its hyper-parameter table):
//! gamma 0.8, clip 0.2, GAE lambda 0.95, 15 epochs, hidden 128, message dimension 64; the learning
//! rate, value clipping and reward scale are this budget's (their docs say why).
//! Time is counted in decision steps: one sample is one agent at one high-level decision.

use serde::{Deserialize, Serialize};

use crate::check::{Check, config_section, fail};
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
        pub updates: usize = 300 => int_in(1, 1 << 30),
        /// Episodes per update, run in parallel.
        pub episodes_per_update: usize = 8 => int_in(1, 4096),
        /// Rollout threads, 0 = one per core (`RAYON_NUM_THREADS` is respected).
        pub jobs: usize = 0 => int_in(0, 1024),
        /// Passes over each rollout (CIHRL: 15).
        pub epochs: usize = 15 => int_in(1, 1000),
        /// Decision steps (each with every agent) per gradient step.
        pub minibatch: usize = 80 => int_in(1, 1 << 24),
        /// Adam learning rate. Default (CIHRL: 1e-4, for millions of steps; at 1e-4 and this
        /// budget the greedy policy was still below random goals after 100 updates).
        pub lr: f64 = 5e-4 => positive,
        /// Discount per decision step (CIHRL: 0.8).
        pub gamma: f64 = 0.8 => float_in(0.0, 1.0, false),
        /// GAE lambda.
        pub gae_lambda: f64 = 0.95 => float_in(0.0, 1.0, false),
        /// Clip range of the probability ratio.
        pub clip: f64 = 0.2,
        /// Clip range of the value change per update, in scaled reward units; 0 = none. Default
        /// (no value normalisation here: clipped at 0.2, the critic trails returns of -10 for hundreds
        /// of updates).
        pub value_clip: f64 = 0.0 => non_negative,
        /// Weight of the value loss.
        pub vf_coef: f64 = 0.5 => non_negative,
        /// Weight of the entropy bonus.
        pub ent_coef: f64 = 0.01 => non_negative,
        /// Weight of the consensus loss (cihrl-consensus only).
        pub consensus_coef: f64 = 0.1 => non_negative,
        /// Global gradient-norm clip; 0 = off. Default (MAPPO's).
        pub max_grad_norm: f64 = 10.0 => non_negative,
        /// Rewards are multiplied by this before training (the returns reported are unscaled).
        pub reward_scale: f64 = 0.01 => positive,
        /// Hidden widths of the actor, the critic and the message encoder (CIHRL: 128).
        pub hidden: Vec<usize> = vec![128, 128],
        /// Width of the consensus messages (CIHRL: 64).
        pub message_dim: usize = 64 => int_in(1, 4096),
        /// Updates between greedy tests on the fixed test seeds (each writes a checkpoint).
        pub test_interval: usize = 10 => int_in(1, 1 << 30),
        /// Test episodes.
        pub test_episodes: usize = 16 => int_in(1, 1 << 20),
    }
}

impl MappoConfig {
    /// The first value outside its range (keys inside `[mappo]`).
    pub fn check(&self) -> Check {
        self.check_fields()?;
        if !(self.clip > 0.0 && self.clip < 1.0) {
            fail("clip", self.clip, "in (0, 1)")?;
        }
        if self.hidden.is_empty() || self.hidden.iter().any(|&w| !(1..=4096).contains(&w)) {
            fail("hidden", format!("{:?}", self.hidden), "a non-empty list of widths in [1, 4096]")?;
        }
        Ok(())
    }
}
