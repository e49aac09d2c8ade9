//! PPO's experience: [`Rollout`] (the samples of whole episodes, flattened) and [`Sampler`], the
//! training-time [`PursuerPolicy`] that draws a ~ N(mean, std^2) from its own seeded stream and
//! records observation, action, log-probability and value. The episodes themselves are run by
//! `runner` (the episode loop lives there).

use std::sync::Arc;

use rand::RngExt;

use crate::env::{PursuerPolicy, PursuerView};
use crate::math::{Real, Vec2};
use crate::policy::{ACTION_DIM, DensePolicy, Features, action_to_accel};
use crate::rng::Rng;

/// The samples of one rollout, flattened over its episodes (step-major within an episode).
#[derive(Clone, Debug, Default)]
pub struct Rollout {
    /// Observations, `obs_dim` per sample.
    pub obs: Vec<f32>,
    /// Sampled actions before clipping, 2 per sample.
    pub actions: Vec<f32>,
    /// Log-probabilities of the actions.
    pub log_probs: Vec<f32>,
    /// V(s) when sampled.
    pub values: Vec<f32>,
    /// Rewards.
    pub rewards: Vec<f32>,
    /// GAE advantages (normalised by [`Rollout::normalise_advantages`]).
    pub advantages: Vec<f32>,
    /// Value targets.
    pub returns: Vec<f32>,
    /// Per episode: the pursuer's undiscounted return.
    pub episode_returns: Vec<Real>,
    /// Per episode: the swarm's time under threat (agent-seconds within the enemy radius).
    pub threat_time: Vec<Real>,
    /// Per episode: UAV-pursuer contacts (captures).
    pub contacts: Vec<usize>,
}

impl Rollout {
    /// Samples held.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether it holds no sample.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Advantages to zero mean and unit standard deviation over the rollout.
    pub fn normalise_advantages(&mut self) {
        let n = self.advantages.len().max(1) as f64;
        let mean = self.advantages.iter().map(|&a| a as f64).sum::<f64>() / n;
        let var = self.advantages.iter().map(|&a| (a as f64 - mean).powi(2)).sum::<f64>() / n;
        let std = var.sqrt() + 1e-8;
        for a in &mut self.advantages {
            *a = ((*a as f64 - mean) / std) as f32;
        }
    }

    /// Appends the samples and episode figures of `other`.
    pub fn append(&mut self, other: Rollout) {
        self.obs.extend(other.obs);
        self.actions.extend(other.actions);
        self.log_probs.extend(other.log_probs);
        self.values.extend(other.values);
        self.rewards.extend(other.rewards);
        self.advantages.extend(other.advantages);
        self.returns.extend(other.returns);
        self.episode_returns.extend(other.episode_returns);
        self.threat_time.extend(other.threat_time);
        self.contacts.extend(other.contacts);
    }
}

/// Draws actions from the Gaussian policy and records what PPO needs.
pub struct Sampler {
    policy: Arc<DensePolicy>,
    rng: Rng,
    features: Features,
    scratch: (Vec<f32>, Vec<f32>),
    obs: Vec<f32>,
    /// What it recorded so far (observations, actions, log-probabilities, values).
    pub out: Rollout,
}

impl Sampler {
    /// A sampler of `policy` drawing from `rng`.
    pub fn new(policy: Arc<DensePolicy>, rng: Rng) -> Self {
        Self {
            policy,
            rng,
            features: Features::new(),
            scratch: Default::default(),
            obs: Vec::new(),
            out: Rollout::default(),
        }
    }

    /// V of an observation (the bootstrap value after the last step).
    pub fn value_of(&mut self, obs: &[f32]) -> f32 {
        self.policy.value(obs, &mut self.scratch)
    }

    /// A standard normal draw (Box-Muller on the sampler's stream).
    fn normal(&mut self) -> f32 {
        let u1: f64 = 1.0 - self.rng.random::<f64>(); // (0, 1]
        let u2: f64 = self.rng.random::<f64>();
        ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
    }
}

impl PursuerPolicy for Sampler {
    fn act(&mut self, view: &PursuerView<'_>) -> Vec2 {
        self.features.observe(view, &self.policy.net, &mut self.obs);
        let mean = self.policy.mean(&self.obs, &mut self.scratch);
        let value = self.policy.value(&self.obs, &mut self.scratch);
        let mut a = [0.0f32; ACTION_DIM];
        for (k, x) in a.iter_mut().enumerate() {
            *x = mean[k] + self.policy.log_std[k].exp() * self.normal();
        }
        self.out.obs.extend_from_slice(&self.obs);
        self.out.actions.extend_from_slice(&a);
        self.out.log_probs.push(self.policy.log_prob(&mean, &a));
        self.out.values.push(value);
        action_to_accel(&a, view.config.max_accel)
    }
}
