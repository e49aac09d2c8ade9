//! The episodes of PPO training: the swarm (its high-level policy with the mid layer) against a
//! [`Sampler`] pursuer, with [`RewardTracker`] paying the pursuer after every step; several
//! episodes run in parallel on a rayon pool and are joined in episode order, so a rollout does not
//! depend on the thread count.

use std::sync::Arc;

use rayon::prelude::*;

use crate::env::{EnvConfig, StepOutcome, SwarmEnv};
use crate::learn::{Rollout, Sampler, gae};
use crate::math::{Real, Vec2};
use crate::policy::{
    DensePolicy, Features, PolicyFactory, PursuerNetConfig, PursuerRewardConfig, pursuer_reward,
};
use crate::rng::Rng;

use crate::runner::run::episode::{EpisodeObserver, EpisodeResult, run_episode};

/// Computes the pursuer's reward after every step from the aim chosen before it, and the
/// observation after the last step (for the bootstrap value).
pub struct RewardTracker<'a> {
    cfg: &'a PursuerRewardConfig,
    net: &'a PursuerNetConfig,
    features: Features,
    before: Vec2,
    aim: Option<Vec2>,
    /// Rewards, one per step.
    pub rewards: Vec<f32>,
    /// The observation after the last step.
    pub last_obs: Vec<f32>,
}

impl<'a> RewardTracker<'a> {
    /// A tracker paying by `cfg`, observing with `net`.
    pub fn new(cfg: &'a PursuerRewardConfig, net: &'a PursuerNetConfig) -> Self {
        Self {
            cfg,
            net,
            features: Features::new(),
            before: Vec2::zeros(),
            aim: None,
            rewards: Vec::new(),
            last_obs: Vec::new(),
        }
    }

    fn remember(&mut self, env: &SwarmEnv) {
        let view = env.pursuer_view();
        self.before = view.position;
        self.aim = self.features.aim(&view);
    }
}

impl EpisodeObserver for RewardTracker<'_> {
    fn on_start(&mut self, env: &SwarmEnv) {
        self.remember(env);
    }

    fn on_step(&mut self, env: &SwarmEnv, _outcome: &StepOutcome) {
        let r = pursuer_reward(self.cfg, self.before, self.aim, &env.pursuer_view());
        self.rewards.push(r as f32);
        self.remember(env);
    }

    fn on_finish(&mut self, env: &SwarmEnv, _result: &EpisodeResult) {
        self.features.observe(&env.pursuer_view(), self.net, &mut self.last_obs);
    }
}

/// Runs one training episode of `seed` with the pursuer sampling from `rng`, and computes its
/// advantages and returns (the episode ends at its time limit, so the last value is bootstrapped).
#[allow(clippy::too_many_arguments)]
pub fn training_episode(
    env_cfg: &EnvConfig,
    factory: &PolicyFactory,
    policy: &Arc<DensePolicy>,
    reward: &PursuerRewardConfig,
    gamma: f32,
    lambda: f32,
    seed: u64,
    rng: Rng,
) -> Rollout {
    let mut high = factory.make();
    let mut sampler = Sampler::new(policy.clone(), rng);
    let mut tracker = RewardTracker::new(reward, &policy.net);
    let result = run_episode(env_cfg, high.as_mut(), &mut sampler, seed, &mut tracker);
    let last_value = sampler.value_of(&tracker.last_obs);
    let mut out = std::mem::take(&mut sampler.out);
    out.rewards = std::mem::take(&mut tracker.rewards);
    // A pursuer parked by `pursuer.kind = none` never acts; keep the lists aligned.
    out.rewards.truncate(out.values.len());
    let dones = vec![false; out.rewards.len()];
    let (adv, ret) = gae(&out.rewards, &out.values, &dones, last_value, gamma, lambda);
    out.advantages = adv;
    out.returns = ret;
    out.episode_returns.push(out.rewards.iter().map(|&r| r as Real).sum());
    out.threat_time.push(result.info.threat_time);
    out.contacts.push(result.info.pursuer_contacts);
    out
}

/// Runs one training episode per `(seed, sampling stream)` on `pool` and joins them in that order.
#[allow(clippy::too_many_arguments)]
pub fn collect_rollout(
    pool: &rayon::ThreadPool,
    env_cfg: &EnvConfig,
    factory: &PolicyFactory,
    policy: &Arc<DensePolicy>,
    reward: &PursuerRewardConfig,
    gamma: f32,
    lambda: f32,
    episodes: &[(u64, Rng)],
) -> Rollout {
    let parts: Vec<Rollout> = pool.install(|| {
        episodes
            .par_iter()
            .map(|(seed, rng)| {
                training_episode(env_cfg, factory, policy, reward, gamma, lambda, *seed, rng.clone())
            })
            .collect()
    });
    let mut all = Rollout::default();
    for p in parts {
        all.append(p);
    }
    all
}
