//! The `[rmix]` and `[cihrl]` sections: one trainer, two uses. Key names follow pymarl / epymarl
//! (batch_size, buffer_size, gamma, lr, epsilon_start / finish / anneal_time,
//! target_update_interval_or_tau, mixing_embed_dim, hypernet_layers, hypernet_embed,
//! grad_norm_clip, double_q, t_max, test_interval, test_nepisode) and mean what they mean there,
//! except that time is counted in decision steps: one agent time step is one high-level decision
//! (50 simulation steps), and a buffer entry is one decision step of the whole swarm, not an
//! episode.

use serde::{Deserialize, Serialize};

use crate::check::{Check, fail, int_in};
use crate::nn::Activation;
use crate::policy::QNetConfig;

use super::mixer::{FinalBias, MixerKind};

/// The trainer's settings (`[rmix]`; `[cihrl]` has the same keys).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RmixConfig {
    /// "rmix" (monotonic hypernetwork mixer), "vdn" (plain sum) or "weighted-vdn"
    /// (sum_i |w_i| Q_i, learned per-agent weights starting at 1). Default "rmix".
    pub mixer: MixerKind,
    /// Mixing width E. Default 32 (the paper says 128 in its table, 16 in its text).
    pub mixing_embed_dim: usize,
    /// Layers of each hypernetwork, 1 or 2. Default 2.
    pub hypernet_layers: usize,
    /// Hidden width of two-layer hypernetworks. Default 64.
    pub hypernet_embed: usize,
    /// Hidden activation of the mixing network: "elu" (default) or "relu" (the paper's form).
    pub activation: Activation,
    /// The paper's ReLU on Q_tot (forces Q_tot >= 0). Default false.
    pub outer_relu: bool,
    /// The RMIX mixer's last bias: "state" (pymarl's V(s), default) or "scalar" (the paper's
    /// b2, one learned number).
    pub final_bias: FinalBias,
    /// Transitions sampled per update. Default 256.
    pub batch_size: usize,
    /// Capacity of the replay buffer, in transitions. Default 20000.
    pub buffer_size: usize,
    /// Discount per decision step. Default 0.95.
    pub gamma: f64,
    /// Adam learning rate. Default 5e-4 (pymarl's; the paper's 1e-5 is far slower to train).
    pub lr: f64,
    /// Global gradient-norm clip; 0 disables. Default 10 (pymarl).
    pub grad_norm_clip: f64,
    /// Double Q-learning: the online network picks the next actions, the target rates them.
    /// false: the plain max of the paper's y_tot, `R + gamma max_k Q_tot^-(s', k)` (per-agent
    /// maxima of the target network, which a monotonic mixer turns into the joint max).
    /// Default true.
    pub double_q: bool,
    /// < 1: soft target update with this tau after every update; >= 1: hard copy every this many
    /// updates. Default 0.01.
    pub target_update_interval_or_tau: f64,
    /// Exploration rate at the start. Default 0.2 (pymarl's 1.0 fills the buffer with uniformly
    /// random role mixes, the worst assignments of this task, and the greedy roles trained on it
    /// ended below random roles).
    pub epsilon_start: f64,
    /// Exploration rate after the anneal. Default 0.05.
    pub epsilon_finish: f64,
    /// Decision steps over which epsilon falls linearly. Default 5000.
    pub epsilon_anneal_time: u64,
    /// Online decision steps of training. Default 12000 (600 episodes of 20 decisions).
    pub t_max: u64,
    /// Decision steps between test runs (greedy roles on the fixed test seeds) and checkpoints.
    /// Default 3000.
    pub test_interval: u64,
    /// Episodes per test run. Default 8.
    pub test_nepisode: usize,
    /// Gradient updates after every training episode (once the buffer holds a batch). Default 8.
    pub updates_per_episode: usize,
    /// Step 1 of Algorithm 1: episodes run before online training with the roles the LLM
    /// proposes in its stage-1 answers, stored in the buffer (`[rmix]` only). Default 0.
    pub offline_episodes: u64,
    /// Factor on the summed reward of a decision step before it is stored (rewards of one decision
    /// step are O(10^2) under the default `window-mean` return). Default 0.01.
    pub reward_scale: f64,
    /// The agent network.
    pub agent: QNetConfig,
}

impl Default for RmixConfig {
    fn default() -> Self {
        Self {
            mixer: MixerKind::Rmix,
            mixing_embed_dim: 32,
            hypernet_layers: 2,
            hypernet_embed: 64,
            activation: Activation::Elu,
            outer_relu: false,
            final_bias: FinalBias::State,
            batch_size: 256,
            buffer_size: 20_000,
            gamma: 0.95,
            lr: 5e-4,
            grad_norm_clip: 10.0,
            double_q: true,
            target_update_interval_or_tau: 0.01,
            epsilon_start: 0.2,
            epsilon_finish: 0.05,
            epsilon_anneal_time: 5_000,
            t_max: 12_000,
            test_interval: 3_000,
            test_nepisode: 8,
            updates_per_episode: 8,
            offline_episodes: 0,
            reward_scale: 0.01,
            agent: QNetConfig::default(),
        }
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
        let bad = |k: &str, v: String, r: &str| fail(k, v, r);
        let unit = |v: f64| v.is_finite() && (0.0..=1.0).contains(&v);
        if !(1..=4096).contains(&self.mixing_embed_dim) {
            return bad("mixing_embed_dim", self.mixing_embed_dim.to_string(), "in [1, 4096]");
        }
        if !(1..=2).contains(&self.hypernet_layers) {
            return bad("hypernet_layers", self.hypernet_layers.to_string(), "1 or 2");
        }
        if !(1..=4096).contains(&self.hypernet_embed) {
            return bad("hypernet_embed", self.hypernet_embed.to_string(), "in [1, 4096]");
        }
        if self.activation == Activation::Tanh {
            return bad("activation", "tanh".into(), "\"elu\" or \"relu\"");
        }
        if !(1..=65_536).contains(&self.batch_size) {
            return bad("batch_size", self.batch_size.to_string(), "in [1, 65536]");
        }
        if !(1..=10_000_000).contains(&self.buffer_size) {
            return bad("buffer_size", self.buffer_size.to_string(), "in [1, 10000000]");
        }
        if !unit(self.gamma) {
            return bad("gamma", self.gamma.to_string(), "in [0, 1]");
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad("lr", self.lr.to_string(), "finite and > 0");
        }
        if !(self.grad_norm_clip.is_finite() && self.grad_norm_clip >= 0.0) {
            return bad("grad_norm_clip", self.grad_norm_clip.to_string(), "finite and >= 0");
        }
        let t = self.target_update_interval_or_tau;
        if !(t.is_finite() && t > 0.0 && (t <= 1.0 || t.fract() == 0.0)) {
            return bad(
                "target_update_interval_or_tau",
                t.to_string(),
                "a tau in (0, 1] or a whole interval >= 1",
            );
        }
        if !unit(self.epsilon_start) {
            return bad("epsilon_start", self.epsilon_start.to_string(), "in [0, 1]");
        }
        if !unit(self.epsilon_finish) {
            return bad("epsilon_finish", self.epsilon_finish.to_string(), "in [0, 1]");
        }
        const TRILLION: u64 = 1_000_000_000_000;
        let steps = [
            ("epsilon_anneal_time", self.epsilon_anneal_time, 0),
            ("t_max", self.t_max, 1),
            ("test_interval", self.test_interval, 1),
        ];
        for (key, v, lo) in steps {
            if !(lo..=TRILLION).contains(&v) {
                return bad(key, v.to_string(), &format!("in [{lo}, {TRILLION}]"));
            }
        }
        int_in("test_nepisode", self.test_nepisode, 1, 1_000_000)?;
        int_in("updates_per_episode", self.updates_per_episode, 1, 10_000)?;
        if self.offline_episodes > 1_000_000 {
            return bad("offline_episodes", self.offline_episodes.to_string(), "in [0, 1000000]");
        }
        if !(self.reward_scale.is_finite() && self.reward_scale > 0.0) {
            return bad("reward_scale", self.reward_scale.to_string(), "finite and > 0");
        }
        if self.agent.hidden.is_empty() || self.agent.hidden.iter().any(|&h| !(1..=4096).contains(&h)) {
            return bad(
                "agent.hidden",
                format!("{:?}", self.agent.hidden),
                "a non-empty list of widths in [1, 4096]",
            );
        }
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
