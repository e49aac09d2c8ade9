//! The PPO pursuer's networks: [`PursuerNet`] (candle: a Gaussian actor over 2D acceleration with
//! a state-independent log standard deviation, and a separate value MLP) for training, and
//! [`DensePolicy`], plain-f32 copies of the same weights for acting, so rollouts and evaluation
//! run no tensor op per step and never touch candle's thread pool.
//!
//! Action: the actor's output `a` in R^2 is clipped to [-1, 1] per axis and scaled by
//! `pursuer.max_accel` ([`action_to_accel`]); log-probabilities are those of the unclipped
//! Gaussian sample (the usual PPO treatment of box actions, as in CleanRL / SB3).

use crate::check::config_section;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::math::{Real, Vec2};
use crate::nn::{Activation, Mlp, NnError, NnResult, ParamStore, Tensor};
use crate::rng::Rng;

/// Width of the action: a 2D acceleration.
pub const ACTION_DIM: usize = 2;

config_section! {
    /// Shape of the pursuer's observation and networks (`[ppo.net]`); a checkpoint's `.toml` holds
    /// the values it was trained with.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct PursuerNetConfig {
        /// Nearest UAVs in the observation (padded and masked when fewer).
        pub neighbours: usize = 5,
        /// Obstacle and wall rays, evenly spaced from +x counter-clockwise.
        pub rays: usize = 8,
        /// Ray range, in m.
        pub ray_range: Real = 3.0,
        /// Hidden layer widths of the actor and of the critic.
        pub hidden: Vec<usize> = vec![64, 64],
        /// Activation between hidden layers.
        pub activation: Activation = Activation::Tanh,
        /// Initial log standard deviation of the action (in units of max_accel).
        pub init_log_std: f32 = -0.5,
    }
}

impl PursuerNetConfig {
    /// Length of the observation vector: 6 + 5 x neighbours + rays.
    pub fn obs_dim(&self) -> usize {
        6 + 5 * self.neighbours + self.rays
    }
}

/// The trainable actor-critic (tensors `actor.K.*`, `critic.K.*`, `log_std`).
pub struct PursuerNet {
    store: ParamStore,
    actor: Mlp,
    critic: Mlp,
    log_std: Tensor,
    cfg: PursuerNetConfig,
}

impl PursuerNet {
    /// A fresh network drawn from `rng`; the actor's last layer is scaled by 0.01 so the initial
    /// mean action is near zero.
    pub fn new(cfg: &PursuerNetConfig, rng: Rng) -> NnResult<Self> {
        let mut store = ParamStore::new(rng);
        let d = cfg.obs_dim();
        let actor = Mlp::new(&mut store, "actor", d, &cfg.hidden, ACTION_DIM, cfg.activation, 0.01)?;
        let critic = Mlp::new(&mut store, "critic", d, &cfg.hidden, 1, cfg.activation, 1.0)?;
        let log_std = store.constant("log_std", &[ACTION_DIM], cfg.init_log_std)?;
        Ok(Self { store, actor, critic, log_std, cfg: cfg.clone() })
    }

    /// The parameters.
    pub fn store(&self) -> &ParamStore {
        &self.store
    }

    /// The shape it was built with.
    pub fn config(&self) -> &PursuerNetConfig {
        &self.cfg
    }

    /// Mean actions `[batch, 2]` of observations `[batch, obs_dim]`.
    pub fn mean(&self, obs: &Tensor) -> NnResult<Tensor> {
        self.actor.forward(obs)
    }

    /// Values `[batch]` of observations `[batch, obs_dim]`.
    pub fn value(&self, obs: &Tensor) -> NnResult<Tensor> {
        Ok(self.critic.forward(obs)?.squeeze(1)?)
    }

    /// The log standard deviation `[2]`.
    pub fn log_std(&self) -> &Tensor {
        &self.log_std
    }

    /// Plain copies of the current weights, for acting.
    pub fn dense(&self) -> NnResult<DensePolicy> {
        let snap = self.store.snapshot();
        let layers = |prefix: &str| -> NnResult<DenseMlp> {
            let mut out = Vec::new();
            for k in 0..=self.cfg.hidden.len() {
                let get = |what: &str| {
                    let name = format!("{prefix}.{k}.{what}");
                    snap.get(&name).cloned().ok_or_else(|| NnError::Checkpoint {
                        path: name.clone().into(),
                        reason: "is missing from the network".to_string(),
                    })
                };
                let w = get("weight")?;
                let (output, input) = w.dims2()?;
                let w = w.flatten_all()?.to_vec1::<f32>()?;
                let b = get("bias")?.to_vec1::<f32>()?;
                out.push(DenseLayer { w, b, input, output });
            }
            Ok(DenseMlp { layers: out, activation: self.cfg.activation })
        };
        let ls = self.log_std.to_vec1::<f32>()?;
        Ok(DensePolicy {
            actor: layers("actor")?,
            critic: layers("critic")?,
            log_std: [ls[0], ls[1]],
            net: self.cfg.clone(),
        })
    }

    /// Writes the weights to `path` (safetensors, atomic).
    pub fn save(&self, path: &Path) -> NnResult<()> {
        self.store.save(path)
    }

    /// Reads weights from `path` (strict: every tensor present with the same shape).
    pub fn load(&self, path: &Path) -> NnResult<()> {
        self.store.load(path)
    }

    /// Reads weights from the bytes of a safetensors file; `path` names it in errors.
    pub fn load_bytes(&self, bytes: &[u8], path: &Path) -> NnResult<()> {
        self.store.load_bytes(path, bytes, None)
    }
}

/// One dense layer, weights row-major `[output][input]`.
#[derive(Clone, Debug)]
struct DenseLayer {
    w: Vec<f32>,
    b: Vec<f32>,
    input: usize,
    output: usize,
}

/// An MLP evaluated with plain loops (one sample at a time).
#[derive(Clone, Debug)]
pub struct DenseMlp {
    layers: Vec<DenseLayer>,
    activation: Activation,
}

impl DenseMlp {
    /// The output of `x`, written into `out`; `scratch` is reused between calls.
    pub fn forward(&self, x: &[f32], scratch: &mut (Vec<f32>, Vec<f32>), out: &mut Vec<f32>) {
        let (cur, next) = scratch;
        cur.clear();
        cur.extend_from_slice(x);
        for (k, l) in self.layers.iter().enumerate() {
            debug_assert_eq!(cur.len(), l.input);
            next.clear();
            for o in 0..l.output {
                let row = &l.w[o * l.input..(o + 1) * l.input];
                let mut s = l.b[o];
                for (w, v) in row.iter().zip(cur.iter()) {
                    s += w * v;
                }
                next.push(s);
            }
            if k + 1 < self.layers.len() {
                for v in next.iter_mut() {
                    *v = match self.activation {
                        Activation::Tanh => v.tanh(),
                        Activation::Relu => v.max(0.0),
                        Activation::Elu => {
                            if *v > 0.0 {
                                *v
                            } else {
                                v.exp_m1()
                            }
                        }
                    };
                }
            }
            std::mem::swap(cur, next);
        }
        out.clear();
        out.extend_from_slice(cur);
    }
}

/// The weights of a [`PursuerNet`] as plain arrays: the mean action, its log std and the value.
#[derive(Clone, Debug)]
pub struct DensePolicy {
    actor: DenseMlp,
    critic: DenseMlp,
    /// Log standard deviation of each action component.
    pub log_std: [f32; ACTION_DIM],
    /// The shape of the observation.
    pub net: PursuerNetConfig,
}

impl DensePolicy {
    /// The mean action of `obs`.
    pub fn mean(&self, obs: &[f32], scratch: &mut (Vec<f32>, Vec<f32>)) -> [f32; ACTION_DIM] {
        let mut out = Vec::with_capacity(ACTION_DIM);
        self.actor.forward(obs, scratch, &mut out);
        [out[0], out[1]]
    }

    /// The value of `obs`.
    pub fn value(&self, obs: &[f32], scratch: &mut (Vec<f32>, Vec<f32>)) -> f32 {
        let mut out = Vec::with_capacity(1);
        self.critic.forward(obs, scratch, &mut out);
        out[0]
    }

    /// Log-density of `action` under N(mean, exp(log_std)^2), summed over the components.
    pub fn log_prob(&self, mean: &[f32; ACTION_DIM], action: &[f32; ACTION_DIM]) -> f32 {
        gaussian_log_prob(mean, &self.log_std, action)
    }
}

/// Log-density of a diagonal Gaussian, summed over the components.
pub fn gaussian_log_prob(mean: &[f32], log_std: &[f32], action: &[f32]) -> f32 {
    let half_ln_2pi = 0.5 * (std::f32::consts::TAU).ln();
    mean.iter()
        .zip(log_std)
        .zip(action)
        .map(|((m, ls), a)| {
            let z = (a - m) / ls.exp();
            -0.5 * z * z - ls - half_ln_2pi
        })
        .sum()
}

/// The acceleration an action asks for: each component clipped to [-1, 1], times `max_accel`.
pub fn action_to_accel(action: &[f32; ACTION_DIM], max_accel: Real) -> Vec2 {
    Vec2::new(action[0].clamp(-1.0, 1.0) as Real, action[1].clamp(-1.0, 1.0) as Real) * max_accel
}
