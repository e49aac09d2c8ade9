//! MAPPO (Yu et al. 2022) for the high-level goal policies: the loss of one minibatch
//! ([`mappo_loss`]) and [`MappoTrainer`], which turns recorded episodes into advantages (GAE over
//! decision steps with the centralised critic V(s); the team reward is shared, so every agent of
//! a step has that step's advantage) and runs the minibatch epochs with Adam.
//!
//! Loss = -mean(min(rho A, clip(rho, 1 - eps, 1 + eps) A)) + vf_coef * 0.5 mean(max((V - R)^2,
//! (V_old + clip(V - V_old, -c, c) - R)^2)) - ent_coef * H + consensus_coef * CE, with rho the
//! categorical probability ratio of the chosen goal, H the mean entropy of the goal distribution
//! and CE the cross-entropy of the consensus head against the share of the agent's neighbours that
//! chose each goal (rows of agents that hear nobody are left out).

use rand::seq::SliceRandom;

use crate::nn::{Adam, AdamConfig, D, DType, NnResult, Tensor, device, log_softmax, matrix, scalar, vector};
use crate::policy::{MappoHeader, MappoNet, MappoStep};
use crate::rng::Rng;

use super::gae::{explained_variance, gae};
use super::mappo_config::MappoConfig;
use super::ppo::{Surrogate, clipped_surrogate, clipped_value_loss};

/// One episode as the trainer needs it.
#[derive(Clone, Debug, Default)]
pub struct MappoEpisode {
    /// The decision rounds.
    pub steps: Vec<MappoStep>,
    /// The (scaled) team reward of each round's window.
    pub rewards: Vec<f32>,
    /// The global state after the last step (bootstrapped: the episode end is a time limit).
    pub final_state: Vec<f32>,
}

/// One minibatch of `m` agent samples from `b` decision steps.
pub struct MappoBatch {
    /// Chosen goals `[m]` (u32).
    pub actions: Tensor,
    /// Their log-probabilities when sampled `[m]`.
    pub old_log_prob: Tensor,
    /// Normalised advantages `[m]` (each agent has its step's).
    pub advantages: Tensor,
    /// Value targets `[b]`.
    pub returns: Tensor,
    /// Values when sampled `[b]`.
    pub old_values: Tensor,
    /// The share of each agent's neighbours that chose each goal `[m, |G|]` (consensus target).
    pub consensus_target: Tensor,
}

/// The loss of a minibatch and its parts.
pub struct MappoLoss {
    /// What is minimised.
    pub total: Tensor,
    /// The clipped surrogate (negated).
    pub policy: Tensor,
    /// The (clipped) value loss, before `vf_coef`.
    pub value: Tensor,
    /// Mean entropy of the goal distributions.
    pub entropy: Tensor,
    /// Consensus cross-entropy (0 without a consensus head).
    pub consensus: Tensor,
    /// mean((rho - 1) - log rho).
    pub approx_kl: Tensor,
    /// Fraction of ratios outside [1 - eps, 1 + eps].
    pub clip_frac: Tensor,
}

/// The MAPPO loss for goal logits `[m, |G|]`, values `[b]` and consensus logits `[m, |G|]`.
pub fn mappo_loss(
    logits: &Tensor,
    values: &Tensor,
    consensus: Option<&Tensor>,
    b: &MappoBatch,
    cfg: &MappoConfig,
) -> NnResult<MappoLoss> {
    let logp_all = log_softmax(logits, D::Minus1)?;
    let logp = logp_all.gather(&b.actions.unsqueeze(1)?, 1)?.squeeze(1)?;
    let sur = clipped_surrogate(&logp, &b.old_log_prob, &b.advantages, cfg.clip)?;
    let value = clipped_value_loss(values, &b.old_values, &b.returns, cfg.value_clip)?;
    let entropy = ((logp_all.exp()? * &logp_all)?.sum(1)?.mean_all()? * -1.0)?;
    let consensus = match consensus {
        Some(c) => {
            let ce = (&b.consensus_target * log_softmax(c, D::Minus1)?)?.sum(1)?;
            let rows = scalar(&b.consensus_target.sum_all()?)?.max(1.0);
            ((ce.sum_all()? * -1.0)? / rows)?
        }
        None => Tensor::zeros((), DType::F32, &device())?,
    };
    let total = (((&sur.policy + (&value * cfg.vf_coef)?)? - (&entropy * cfg.ent_coef)?)?
        + (&consensus * cfg.consensus_coef)?)?;
    let Surrogate { policy, approx_kl, clip_frac } = sur;
    Ok(MappoLoss { total, policy, value, entropy, consensus, approx_kl, clip_frac })
}

/// Means over the gradient steps of one update.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MappoStats {
    /// Surrogate loss.
    pub policy_loss: f64,
    /// Value loss.
    pub value_loss: f64,
    /// Entropy of the goal distribution.
    pub entropy: f64,
    /// Consensus cross-entropy.
    pub consensus_loss: f64,
    /// Approximate KL.
    pub approx_kl: f64,
    /// Fraction of clipped ratios.
    pub clip_frac: f64,
    /// Gradient norm before clipping.
    pub grad_norm: f64,
    /// Explained variance of the critic on the rollout.
    pub explained_variance: f64,
    /// Gradient steps taken.
    pub grad_steps: usize,
}

/// The network being trained and its optimiser.
pub struct MappoTrainer {
    /// Actor, messages, consensus head and critic.
    pub net: MappoNet,
    /// Its optimiser.
    pub adam: Adam,
    cfg: MappoConfig,
}

/// The rollout flattened over its decision steps.
struct Flat {
    steps: usize,
    agents: usize,
    features: Vec<f32>,
    adjacency: Vec<f32>,
    actions: Vec<u32>,
    log_probs: Vec<f32>,
    states: Vec<f32>,
}

impl MappoTrainer {
    /// A fresh network for `header` (from `rng`) and its optimiser.
    pub fn new(cfg: &MappoConfig, header: MappoHeader, rng: Rng) -> NnResult<Self> {
        let net = MappoNet::new(header, rng)?;
        let adam = Adam::new(
            net.store(),
            AdamConfig { lr: cfg.lr, grad_norm_clip: cfg.max_grad_norm, ..AdamConfig::default() },
        )?;
        Ok(Self { net, adam, cfg: cfg.clone() })
    }

    fn flatten(&self, episodes: &[MappoEpisode]) -> Flat {
        let all = || episodes.iter().flat_map(|e| &e.steps);
        let agents = all().next().map_or(0, |s| s.actions.len());
        let mut f = Flat {
            steps: 0,
            agents,
            features: Vec::new(),
            adjacency: Vec::new(),
            actions: Vec::new(),
            log_probs: Vec::new(),
            states: Vec::new(),
        };
        for s in all() {
            f.steps += 1;
            f.features.extend_from_slice(&s.features);
            f.adjacency.extend_from_slice(&s.adjacency);
            f.actions.extend_from_slice(&s.actions);
            f.log_probs.extend_from_slice(&s.log_probs);
            f.states.extend_from_slice(&s.state);
        }
        f
    }

    /// Advantages (normalised) and returns per step, and the values they were computed with.
    fn advantages(
        &self,
        episodes: &[MappoEpisode],
        states: &Tensor,
    ) -> NnResult<(Vec<f32>, Vec<f32>, Vec<f32>)> {
        let values = self.net.value(states)?.to_vec1::<f32>()?;
        let sd = self.net.header().state_dim;
        let finals: Vec<f32> = episodes.iter().flat_map(|e| e.final_state.iter().copied()).collect();
        let last = self.net.value(&matrix(&finals, episodes.len(), sd)?)?.to_vec1::<f32>()?;
        let (gamma, lambda) = (self.cfg.gamma as f32, self.cfg.gae_lambda as f32);
        let (mut adv, mut ret) = (Vec::with_capacity(values.len()), Vec::with_capacity(values.len()));
        let mut at = 0;
        for (e, ep) in episodes.iter().enumerate() {
            let t = ep.steps.len();
            let (a, r) = gae(&ep.rewards, &values[at..at + t], &vec![false; t], last[e], gamma, lambda);
            adv.extend(a);
            ret.extend(r);
            at += t;
        }
        let n = adv.len().max(1) as f64;
        let mean = adv.iter().map(|&a| a as f64).sum::<f64>() / n;
        let std = (adv.iter().map(|&a| (a as f64 - mean).powi(2)).sum::<f64>() / n).sqrt() + 1e-8;
        for a in &mut adv {
            *a = ((*a as f64 - mean) / std) as f32;
        }
        Ok((adv, ret, values))
    }

    /// `epochs` passes of shuffled minibatches of decision steps over `episodes`.
    pub fn update(&mut self, episodes: &[MappoEpisode], rng: &mut Rng) -> NnResult<MappoStats> {
        let f = self.flatten(episodes);
        let (t, n) = (f.steps, f.agents);
        let mut stats = MappoStats::default();
        if t == 0 || n == 0 {
            return Ok(stats);
        }
        let spec = self.net.header().spec;
        let (d, goals, sd) = (spec.dim(), spec.actions, self.net.header().state_dim);
        let dev = device();
        let states = matrix(&f.states, t, sd)?;
        let (adv, ret, values) = self.advantages(episodes, &states)?;
        stats.explained_variance = explained_variance(&values, &ret);
        // The consensus target: the reach-weighted share of the neighbours' chosen goals.
        let mut target = vec![0.0f32; t * n * goals];
        for s in 0..t {
            for i in 0..n {
                for j in 0..n {
                    let w = f.adjacency[(s * n + i) * n + j];
                    if w > 0.0 {
                        target[(s * n + i) * goals + f.actions[s * n + j] as usize] += w;
                    }
                }
            }
        }
        let features = Tensor::from_slice(&f.features, (t, n, d), &dev)?;
        let adjacency = Tensor::from_slice(&f.adjacency, (t, n, n), &dev)?;
        let actions = Tensor::from_slice(&f.actions, (t, n), &dev)?;
        let old_log_prob = Tensor::from_slice(&f.log_probs, (t, n), &dev)?;
        let target = Tensor::from_slice(&target, (t, n, goals), &dev)?;
        let adv_agents: Vec<f32> = adv.iter().flat_map(|&a| std::iter::repeat_n(a, n)).collect();
        let advantages = Tensor::from_slice(&adv_agents, (t, n), &dev)?;
        let (returns, old_values) = (vector(&ret)?, vector(&values)?);
        let mb = self.cfg.minibatch.clamp(1, t);
        let mut order: Vec<u32> = (0..t as u32).collect();
        for _ in 0..self.cfg.epochs {
            order.shuffle(rng);
            for chunk in order.chunks(mb) {
                let b = chunk.len();
                let idx = Tensor::from_slice(chunk, b, &dev)?;
                let per_agent =
                    |x: &Tensor| -> NnResult<Tensor> { Ok(x.index_select(&idx, 0)?.flatten_all()?) };
                let batch = MappoBatch {
                    actions: per_agent(&actions)?,
                    old_log_prob: per_agent(&old_log_prob)?,
                    advantages: per_agent(&advantages)?,
                    returns: returns.index_select(&idx, 0)?,
                    old_values: old_values.index_select(&idx, 0)?,
                    consensus_target: target.index_select(&idx, 0)?.reshape((b * n, goals))?,
                };
                let input = self
                    .net
                    .actor_input(&features.index_select(&idx, 0)?, &adjacency.index_select(&idx, 0)?)?;
                let logits = self.net.logits(&input)?;
                let cons = self.net.consensus_logits(&input)?;
                let v = self.net.value(&states.index_select(&idx, 0)?)?;
                let loss = mappo_loss(&logits, &v, cons.as_ref(), &batch, &self.cfg)?;
                stats.grad_norm += self.adam.backward_step(&loss.total)?;
                stats.policy_loss += scalar(&loss.policy)?;
                stats.value_loss += scalar(&loss.value)?;
                stats.entropy += scalar(&loss.entropy)?;
                stats.consensus_loss += scalar(&loss.consensus)?;
                stats.approx_kl += scalar(&loss.approx_kl)?;
                stats.clip_frac += scalar(&loss.clip_frac)?;
                stats.grad_steps += 1;
            }
        }
        let k = stats.grad_steps.max(1) as f64;
        for v in [
            &mut stats.policy_loss,
            &mut stats.value_loss,
            &mut stats.entropy,
            &mut stats.consensus_loss,
            &mut stats.approx_kl,
            &mut stats.clip_frac,
            &mut stats.grad_norm,
        ] {
            *v /= k;
        }
        Ok(stats)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::Var;

    /// One decision step of two agents and two goals. Agent 0: logits (0, 0), ratio 1, A = 1,
    /// hears agent 1 (who chose goal 0). Agent 1: logits (ln 3, 0), p = (0.75, 0.25), ratio 1.5
    /// (clipped at 1.2 with A = 2: no policy gradient), hears nobody (no consensus term).
    #[test]
    fn loss_and_gradients_match_a_hand_computed_batch() {
        let logits = Var::from_tensor(&matrix(&[0.0, 0.0, 3f32.ln(), 0.0], 2, 2).unwrap()).unwrap();
        let cons = Var::from_tensor(&matrix(&[0.0, 0.0, 5.0, -5.0], 2, 2).unwrap()).unwrap();
        let values = Var::from_tensor(&vector(&[0.5]).unwrap()).unwrap();
        let batch = MappoBatch {
            actions: Tensor::from_slice(&[0u32, 0], 2, &device()).unwrap(),
            old_log_prob: vector(&[0.5f32.ln(), 0.5f32.ln()]).unwrap(),
            advantages: vector(&[1.0, 2.0]).unwrap(),
            returns: vector(&[1.0]).unwrap(),
            old_values: vector(&[0.0]).unwrap(),
            consensus_target: matrix(&[1.0, 0.0, 0.0, 0.0], 2, 2).unwrap(),
        };
        let cfg = MappoConfig {
            clip: 0.2,
            value_clip: 0.0,
            vf_coef: 0.5,
            ent_coef: 0.01,
            consensus_coef: 0.1,
            ..MappoConfig::default()
        };
        let loss =
            mappo_loss(logits.as_tensor(), values.as_tensor(), Some(cons.as_tensor()), &batch, &cfg).unwrap();
        let s = |t: &Tensor| scalar(t).unwrap();
        // Surrogate: -(min(1, 1) + min(1.5 * 2, 1.2 * 2)) / 2 = -1.7.
        assert!((s(&loss.policy) + 1.7).abs() < 1e-5, "{}", s(&loss.policy));
        // Value: 0.5 (0.5 - 1)^2 = 0.125.
        assert!((s(&loss.value) - 0.125).abs() < 1e-6);
        // Entropy: (ln 2 + (-(0.75 ln 0.75 + 0.25 ln 0.25))) / 2.
        let h1 = -(0.75f64 * 0.75f64.ln() + 0.25 * 0.25f64.ln());
        assert!((s(&loss.entropy) - (2f64.ln() + h1) / 2.0).abs() < 1e-5);
        // Consensus: agent 0's CE against (1, 0) at uniform logits is ln 2; agent 1 is left out.
        assert!((s(&loss.consensus) - 2f64.ln()).abs() < 1e-5);
        let total = -1.7 + 0.5 * 0.125 - 0.01 * (2f64.ln() + h1) / 2.0 + 0.1 * 2f64.ln();
        assert!((s(&loss.total) - total).abs() < 1e-5, "{} vs {total}", s(&loss.total));
        assert!((s(&loss.approx_kl) - (0.5 - 1.5f64.ln()) / 2.0).abs() < 1e-5);
        assert!((s(&loss.clip_frac) - 0.5).abs() < 1e-6);

        let grads = loss.total.backward().unwrap();
        let g = |v: &Var| grads.get(v.as_tensor()).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        // Agent 0: -(1/2) A rho (onehot - p) = (-0.25, 0.25); the entropy gradient at uniform is 0.
        // Agent 1: clipped, so only the entropy: -ent_coef (1/2) dH/dl, dH/dl_k = -p_k (ln p_k + H).
        let dh0 = -0.75 * (0.75f64.ln() + h1);
        let e = (-0.01 * 0.5 * dh0) as f32;
        let gl = g(&logits);
        for (x, y) in gl.iter().zip([-0.25, 0.25, e, -e]) {
            assert!((x - y).abs() < 1e-6, "{gl:?}");
        }
        // d/dV = vf_coef * (V - R) = -0.25.
        assert!((g(&values)[0] + 0.25).abs() < 1e-6);
        // Consensus: coef (p - target) / rows = 0.1 (-0.5, 0.5) for agent 0, nothing for agent 1.
        let gc = g(&cons);
        for (x, y) in gc.iter().zip([-0.05, 0.05, 0.0, 0.0]) {
            assert!((x - y).abs() < 1e-6, "{gc:?}");
        }
    }
}
