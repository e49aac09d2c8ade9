//! Clipped PPO (Schulman et al. 2017) for the pursuer: the loss of one minibatch ([`ppo_loss`])
//! and [`PpoTrainer`], which runs the minibatch epochs of one update over a [`Rollout`] with
//! Adam and global gradient-norm clipping.
//!
//! Loss = -mean(min(rho A, clip(rho, 1 - eps, 1 + eps) A)) + vf_coef * 0.5 mean(max((V - R)^2,
//! (V_old + clip(V - V_old, -c, c) - R)^2)) - ent_coef * H, with rho = exp(log pi - log pi_old),
//! advantages normalised over the whole rollout, and H the Gaussian's entropy.

use rand::seq::SliceRandom;

use crate::nn::{Adam, AdamConfig, NnResult, Tensor, matrix, scalar, vector};
use crate::policy::{ACTION_DIM, PursuerNet};
use crate::rng::Rng;

use super::config::PpoConfig;
use super::rollout::Rollout;

/// One minibatch: rows of a rollout.
pub struct Batch {
    /// Observations `[n, obs_dim]`.
    pub obs: Tensor,
    /// Sampled (unclipped) actions `[n, 2]`.
    pub actions: Tensor,
    /// Log-probabilities of the actions when sampled `[n]`.
    pub old_log_prob: Tensor,
    /// Normalised advantages `[n]`.
    pub advantages: Tensor,
    /// Value targets `[n]`.
    pub returns: Tensor,
    /// Values when sampled `[n]`.
    pub old_values: Tensor,
}

/// The loss of a minibatch and its parts.
pub struct PpoLoss {
    /// What is minimised.
    pub total: Tensor,
    /// The clipped surrogate (negated).
    pub policy: Tensor,
    /// The (clipped) value loss, before `vf_coef`.
    pub value: Tensor,
    /// Entropy of the action distribution (per sample).
    pub entropy: Tensor,
    /// mean((rho - 1) - log rho), the low-variance KL estimate.
    pub approx_kl: Tensor,
    /// Fraction of samples whose ratio left [1 - eps, 1 + eps].
    pub clip_frac: Tensor,
}

/// The clipped surrogate of PPO and its diagnostics, shared by the pursuer's and MAPPO's losses.
pub(super) struct Surrogate {
    /// -mean(min(rho A, clip(rho, 1 - eps, 1 + eps) A)).
    pub policy: Tensor,
    /// mean((rho - 1) - log rho), detached.
    pub approx_kl: Tensor,
    /// Fraction of ratios outside [1 - eps, 1 + eps], detached.
    pub clip_frac: Tensor,
}

/// The clipped surrogate of `log_prob` against `old_log_prob` with `advantages` and clip `eps`.
pub(super) fn clipped_surrogate(
    log_prob: &Tensor,
    old_log_prob: &Tensor,
    advantages: &Tensor,
    eps: f64,
) -> NnResult<Surrogate> {
    let log_ratio = (log_prob - old_log_prob)?;
    let ratio = log_ratio.exp()?;
    let s1 = (&ratio * advantages)?;
    let s2 = (ratio.clamp(1.0 - eps, 1.0 + eps)? * advantages)?;
    let policy = (s1.minimum(&s2)?.mean_all()? * -1.0)?;
    let approx_kl = ((&ratio - 1.0)? - &log_ratio)?.mean_all()?.detach();
    let clip_frac = ((&ratio - 1.0)?.abs()?.gt(eps)?.to_dtype(crate::nn::DType::F32)?.mean_all()?).detach();
    Ok(Surrogate { policy, approx_kl, clip_frac })
}

/// 0.5 mean((V - R)^2), or with `clip` > 0 0.5 mean(max((V - R)^2, (V_old + clip(V - V_old, -c, c)
/// - R)^2)).
pub(super) fn clipped_value_loss(
    values: &Tensor,
    old_values: &Tensor,
    returns: &Tensor,
    clip: f64,
) -> NnResult<Tensor> {
    let err = (values - returns)?.sqr()?;
    if clip > 0.0 {
        let clipped = (old_values + (values - old_values)?.clamp(-clip, clip)?)?;
        let err_c = (clipped - returns)?.sqr()?;
        Ok((err.maximum(&err_c)?.mean_all()? * 0.5)?)
    } else {
        Ok((err.mean_all()? * 0.5)?)
    }
}

/// The PPO loss for action means `[n, 2]`, log std `[2]` and values `[n]`.
pub fn ppo_loss(
    mean: &Tensor,
    log_std: &Tensor,
    values: &Tensor,
    b: &Batch,
    cfg: &PpoConfig,
) -> NnResult<PpoLoss> {
    let half_ln_2pi = 0.5 * std::f64::consts::TAU.ln();
    let z = b.actions.broadcast_sub(mean)?.broadcast_div(&log_std.exp()?)?;
    let log_prob = ((z.sqr()? * -0.5)?.broadcast_sub(log_std)? - half_ln_2pi)?.sum(1)?;
    let sur = clipped_surrogate(&log_prob, &b.old_log_prob, &b.advantages, cfg.clip)?;
    let value = clipped_value_loss(values, &b.old_values, &b.returns, cfg.value_clip)?;
    let entropy = (log_std + (0.5 + half_ln_2pi))?.sum_all()?;
    let total = ((&sur.policy + (&value * cfg.vf_coef)?)? - (&entropy * cfg.ent_coef)?)?;
    let Surrogate { policy, approx_kl, clip_frac } = sur;
    Ok(PpoLoss { total, policy, value, entropy, approx_kl, clip_frac })
}

/// Means over the gradient steps of one update.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    /// Surrogate loss.
    pub policy_loss: f64,
    /// Value loss.
    pub value_loss: f64,
    /// Entropy.
    pub entropy: f64,
    /// Approximate KL between the rollout policy and the updated one.
    pub approx_kl: f64,
    /// Fraction of clipped ratios.
    pub clip_frac: f64,
    /// Gradient norm before clipping.
    pub grad_norm: f64,
    /// Gradient steps taken.
    pub grad_steps: usize,
}

/// The network being trained and its optimiser.
pub struct PpoTrainer {
    /// The actor-critic.
    pub net: PursuerNet,
    /// Its optimiser.
    pub adam: Adam,
    cfg: PpoConfig,
}

impl PpoTrainer {
    /// A fresh network (from `rng`) and optimiser.
    pub fn new(cfg: &PpoConfig, rng: Rng) -> NnResult<Self> {
        let net = PursuerNet::new(&cfg.net, rng)?;
        let adam = Adam::new(
            net.store(),
            AdamConfig { lr: cfg.lr, grad_norm_clip: cfg.max_grad_norm, ..AdamConfig::default() },
        )?;
        Ok(Self { net, adam, cfg: cfg.clone() })
    }

    /// `epochs` passes of shuffled minibatches over `rollout` (advantages already normalised).
    pub fn update(&mut self, rollout: &Rollout, rng: &mut Rng) -> NnResult<UpdateStats> {
        let n = rollout.len();
        let d = self.cfg.net.obs_dim();
        let obs = matrix(&rollout.obs, n, d)?;
        let actions = matrix(&rollout.actions, n, ACTION_DIM)?;
        let old_log_prob = vector(&rollout.log_probs)?;
        let advantages = vector(&rollout.advantages)?;
        let returns = vector(&rollout.returns)?;
        let old_values = vector(&rollout.values)?;
        let mb = self.cfg.minibatch.clamp(1, n.max(1));
        let mut order: Vec<u32> = (0..n as u32).collect();
        let mut stats = UpdateStats::default();
        for _ in 0..self.cfg.epochs {
            order.shuffle(rng);
            for chunk in order.chunks(mb) {
                let idx = Tensor::from_slice(chunk, chunk.len(), &crate::nn::device())?;
                let batch = Batch {
                    obs: obs.index_select(&idx, 0)?,
                    actions: actions.index_select(&idx, 0)?,
                    old_log_prob: old_log_prob.index_select(&idx, 0)?,
                    advantages: advantages.index_select(&idx, 0)?,
                    returns: returns.index_select(&idx, 0)?,
                    old_values: old_values.index_select(&idx, 0)?,
                };
                let mean = self.net.mean(&batch.obs)?;
                let values = self.net.value(&batch.obs)?;
                let loss = ppo_loss(&mean, self.net.log_std(), &values, &batch, &self.cfg)?;
                stats.grad_norm += self.adam.backward_step(&loss.total)?;
                stats.policy_loss += scalar(&loss.policy)?;
                stats.value_loss += scalar(&loss.value)?;
                stats.entropy += scalar(&loss.entropy)?;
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
    use crate::nn::{Var, vector};

    /// Two samples, std 1: sample 0 has ratio 1 (inside the clip range), sample 1 ratio 1.5
    /// (clipped at 1.2 with a positive advantage, so it sends no policy gradient).
    #[test]
    fn loss_and_gradients_match_a_hand_computed_batch() {
        let ln_2pi = std::f64::consts::TAU.ln();
        let actions = [1.0f32, 0.0, -1.0, 2.0];
        // Mean of sample 0 is 0.5 below its action in x: z = (0.5, 0).
        let mean = Var::from_tensor(&matrix(&[0.5, 0.0, -1.0, 2.0], 2, 2).unwrap()).unwrap();
        let log_std = Var::from_tensor(&vector(&[0.0, 0.0]).unwrap()).unwrap();
        let values = Var::from_tensor(&vector(&[0.5, 2.0]).unwrap()).unwrap();
        let logp0 = -0.125 - ln_2pi; // -0.5 z^2 - log std - 0.5 ln 2pi, summed over 2 axes
        let logp1 = -ln_2pi;
        let batch = Batch {
            obs: matrix(&[0.0; 2], 2, 1).unwrap(),
            actions: matrix(&actions, 2, 2).unwrap(),
            old_log_prob: vector(&[logp0 as f32, (logp1 - 1.5f64.ln()) as f32]).unwrap(),
            advantages: vector(&[1.0, 2.0]).unwrap(),
            // Sample 1's value moved 2 from 0: clipped to 1, (1 - 3)^2 = 4 > (2 - 3)^2 = 1.
            returns: vector(&[1.0, 3.0]).unwrap(),
            old_values: vector(&[0.0, 0.0]).unwrap(),
        };
        let cfg =
            PpoConfig { clip: 0.2, value_clip: 1.0, vf_coef: 0.5, ent_coef: 0.01, ..PpoConfig::default() };
        let loss = ppo_loss(mean.as_tensor(), log_std.as_tensor(), values.as_tensor(), &batch, &cfg).unwrap();
        let s = |t: &Tensor| scalar(t).unwrap();
        // Surrogate: -(min(1 * 1, 1 * 1) + min(1.5 * 2, 1.2 * 2)) / 2 = -1.7.
        assert!((s(&loss.policy) + 1.7).abs() < 1e-5, "{}", s(&loss.policy));
        // Value: 0.5 * mean((0.5 - 1)^2, 4) = 1.0625.
        assert!((s(&loss.value) - 1.0625).abs() < 1e-5);
        // Entropy: 2 * 0.5 (1 + ln 2pi) = 2.837877.
        assert!((s(&loss.entropy) - 2.837_877).abs() < 1e-5);
        // Total: -1.7 + 0.5 * 1.0625 - 0.01 * 2.837877.
        assert!((s(&loss.total) - (-1.7 + 0.53125 - 0.028_378_77)).abs() < 1e-5);
        // KL: ((1 - 1 - 0) + (1.5 - 1 - ln 1.5)) / 2; half the ratios are clipped.
        assert!((s(&loss.approx_kl) - (0.5 - 1.5f64.ln()) / 2.0).abs() < 1e-5);
        assert!((s(&loss.clip_frac) - 0.5).abs() < 1e-6);

        let grads = loss.total.backward().unwrap();
        let g = |v: &Var| grads.get(v.as_tensor()).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        // d/dmean_0 = -(1/2) A_0 rho_0 (a - m)/sigma^2 = (-0.25, 0); sample 1 is clipped: 0.
        let gm = g(&mean);
        for (x, y) in gm.iter().zip([-0.25, 0.0, 0.0, 0.0]) {
            assert!((x - y).abs() < 1e-5, "{gm:?}");
        }
        // d/dlog_std = -(1/2) A_0 rho_0 (z^2 - 1) - ent_coef = (0.375 - 0.01, 0.5 - 0.01).
        let gs = g(&log_std);
        assert!((gs[0] - 0.365).abs() < 1e-5 && (gs[1] - 0.49).abs() < 1e-5, "{gs:?}");
        // d/dV_0 = vf_coef * 0.5 * (1/2) * 2 (V - R) = -0.125; V_1's clipped branch is flat: 0.
        let gv = g(&values);
        assert!((gv[0] + 0.125).abs() < 1e-5 && gv[1].abs() < 1e-6, "{gv:?}");
    }
}
