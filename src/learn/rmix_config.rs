//! The `[rmix]` and `[cihrl]` sections: one trainer, two uses. Key names follow pymarl / epymarl
//! (batch_size, buffer_size, gamma, lr, epsilon_start / finish / anneal_time,
//! target_update_interval_or_tau, mixing_embed_dim, hypernet_layers, hypernet_embed,
//! grad_norm_clip, double_q, t_max, test_interval, test_nepisode) and mean what they mean there,
//! except that time is counted in decision steps: one agent time step is one high-level decision
//! (50 simulation steps), and a buffer entry is one decision step of the whole swarm, not an
//! episode.

use serde::{Deserialize, Serialize};

use crate::check::{Check, config_section, require};
use crate::nn::Activation;
use crate::policy::QNetConfig;

use super::mixer::{FinalBias, MixerKind};

/// The largest step count a trainer key accepts (a trillion decision steps).
const TRILLION: usize = 1_000_000_000_000;

config_section! {
    /// The trainer's settings (`[rmix]`; `[cihrl]` has the same keys).
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct RmixConfig {
        /// "rmix" (monotonic hypernetwork mixer), "vdn" (plain sum) or "weighted-vdn"
        /// (sum_i |w_i| Q_i, learned per-agent weights starting at 1).
        pub mixer: MixerKind = MixerKind::Rmix,
        /// Mixing width E. Default (the paper says 128 in its table, 16 in its text).
        pub mixing_embed_dim: usize = 32 => int_in(1, 4096),
        /// Layers of each hypernetwork, 1 or 2.
        pub hypernet_layers: usize = 2,
        /// Hidden width of two-layer hypernetworks.
        pub hypernet_embed: usize = 64 => int_in(1, 4096),
        /// Hidden activation of the mixing network: "elu" (default) or "relu" (the paper's form).
        pub activation: Activation = Activation::Elu,
        /// The paper's ReLU on Q_tot (forces Q_tot >= 0).
        pub outer_relu: bool = false,
        /// The RMIX mixer's last bias: "state" (pymarl's V(s), default) or "scalar" (the paper's
        /// b2, one learned number).
        pub final_bias: FinalBias = FinalBias::State,
        /// Transitions sampled per update.
        pub batch_size: usize = 256 => int_in(1, 65_536),
        /// Capacity of the replay buffer, in transitions.
        pub buffer_size: usize = 20_000 => int_in(1, 10_000_000),
        /// Discount per decision step.
        pub gamma: f64 = 0.95 => float_in(0.0, 1.0, false),
        /// Adam learning rate. Default (pymarl's; the paper's 1e-5 is far slower to train).
        pub lr: f64 = 5e-4 => positive,
        /// Global gradient-norm clip; 0 disables. Default (pymarl).
        pub grad_norm_clip: f64 = 10.0 => non_negative,
        /// Double Q-learning: the online network picks the next actions, the target rates them.
        /// false: the plain max of the paper's y_tot, `R + gamma max_k Q_tot^-(s', k)` (per-agent
        /// maxima of the target network, which a monotonic mixer turns into the joint max).
        pub double_q: bool = true,
        /// < 1: soft target update with this tau after every update; >= 1: hard copy every this many
        /// updates.
        pub target_update_interval_or_tau: f64 = 0.01,
        /// Exploration rate at the start. Default (pymarl's 1.0 fills the buffer with uniformly
        /// random role mixes, the worst assignments of this task, and the greedy roles trained on it
        /// ended below random roles).
        pub epsilon_start: f64 = 0.2 => float_in(0.0, 1.0, false),
        /// Exploration rate after the anneal.
        pub epsilon_finish: f64 = 0.05 => float_in(0.0, 1.0, false),
        /// Decision steps over which epsilon falls linearly.
        pub epsilon_anneal_time: u64 = 5_000 => int_in(0, TRILLION),
        /// Online decision steps of training. Default (600 episodes of 20 decisions).
        pub t_max: u64 = 12_000 => int_in(1, TRILLION),
        /// Decision steps between test runs (greedy roles on the fixed test seeds) and checkpoints.
        pub test_interval: u64 = 3_000 => int_in(1, TRILLION),
        /// Episodes per test run.
        pub test_nepisode: usize = 8 => int_in(1, 1_000_000),
        /// Gradient updates after every training episode (once the buffer holds a batch).
        pub updates_per_episode: usize = 8 => int_in(1, 10_000),
        /// Step 1 of Algorithm 1: episodes run before online training with the roles the LLM
        /// proposes in its stage-1 answers, stored in the buffer (`[rmix]` only).
        pub offline_episodes: u64 = 0 => int_in(0, 1_000_000),
        /// Factor on the summed reward of a decision step before it is stored (rewards of one decision
        /// step are O(10^2) under the default `window-mean` return).
        pub reward_scale: f64 = 0.01 => positive,
        /// The agent network.
        pub agent: QNetConfig = QNetConfig::default(),
    }
}

impl RmixConfig {
    /// Epsilon after `t` decision steps (linear anneal, then constant).
    pub fn epsilon(&self, t: u64) -> f64 {
        if self.epsilon_anneal_time == 0 {
            return self.epsilon_finish;
        }
        let frac = (t as f64 / self.epsilon_anneal_time as f64).min(1.0);
        self.epsilon_start + frac * (self.epsilon_finish - self.epsilon_start)
    }

    /// Checks the ranges; `(key, value, rule)` of the first violation, keys relative to the section.
    pub fn check(&self) -> Check {
        self.check_fields()?;
        require((1..=2).contains(&self.hypernet_layers), "hypernet_layers", self.hypernet_layers, "1 or 2")?;
        require(self.activation != Activation::Tanh, "activation", "tanh", "\"elu\" or \"relu\"")?;
        let t = self.target_update_interval_or_tau;
        require(
            t.is_finite() && t > 0.0 && (t <= 1.0 || t.fract() == 0.0),
            "target_update_interval_or_tau",
            t,
            "a tau in (0, 1] or a whole interval >= 1",
        )?;
        require(
            !self.agent.hidden.is_empty() && self.agent.hidden.iter().all(|&h| (1..=4096).contains(&h)),
            "agent.hidden",
            format!("{:?}", self.agent.hidden),
            "a non-empty list of widths in [1, 4096]",
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn epsilon_falls_linearly_then_stays() {
        let c = RmixConfig {
            epsilon_start: 1.0,
            epsilon_finish: 0.1,
            epsilon_anneal_time: 100,
            ..Default::default()
        };
        assert_eq!(c.epsilon(0), 1.0);
        assert!((c.epsilon(50) - 0.55).abs() < 1e-12);
        assert!((c.epsilon(100) - 0.1).abs() < 1e-12 && (c.epsilon(10_000) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn defaults_pass_and_a_bad_tau_is_named() {
        assert!(RmixConfig::default().check().is_ok());
        let c = RmixConfig { target_update_interval_or_tau: 2.5, ..Default::default() };
        assert_eq!(c.check().unwrap_err().key, "target_update_interval_or_tau");
    }

    #[test]
    fn a_bad_final_bias_or_mixer_is_one_line_naming_the_key() {
        use crate::config::{Layers, resolve};
        for (set, key, known) in [
            ("rmix.final_bias=\"vs\"", "rmix.final_bias", "`scalar`"),
            ("cihrl.final_bias=\"none\"", "cihrl.final_bias", "`state`"),
            ("rmix.mixer=\"qplex\"", "rmix.mixer", "`weighted-vdn`"),
        ] {
            let layers = Layers { sets: vec![set.to_string()], ..Layers::default() };
            let e = resolve(&layers).unwrap_err();
            assert_eq!(e.key(), Some(key), "{e}");
            let s = e.to_string();
            assert!(!s.contains('\n') && s.contains(&format!("`{key}`")) && s.contains(known), "{s}");
        }
        // The spellings that are meant to work do.
        let sets = ["rmix.final_bias=\"scalar\"", "rmix.mixer=\"weighted-vdn\""].map(String::from).to_vec();
        let c = resolve(&Layers { sets, ..Layers::default() }).unwrap();
        assert_eq!((c.rmix.final_bias, c.rmix.mixer), (FinalBias::Scalar, MixerKind::WeightedVdn));
    }
}
