//! [`QLearner`]: the shared agent network, the mixer, their target copies and Adam, with the TD
//! update of Algorithm 1: `y = R + gamma (1 - done) Q_tot^-(s', argmax_k Q_i(o'_i, .))`, loss
//! `mean (Q_tot(s, k) - y)^2`, then a soft (tau) or hard (every n updates) target update.
//! `double_q` picks the argmax with the online agent network; without it the target network
//! picks its own per-agent maxima, which is the paper's plain `y_tot = R + gamma max_k' Q_tot^-`
//! because every mixer here is monotonic in each Q_i.
//!
//! The online and the target networks live in one [`ParamStore`] each (`agent.*` then
//! `mixer.*`), so one checkpoint file holds a whole network and the agent part alone is what a
//! policy loads.

use std::path::Path;

use crate::nn::{Adam, AdamConfig, NnResult, ParamStore, Tensor, matrix, scalar, vector};
use crate::policy::{FeatureSpec, QNet, argmax};
use crate::rng::{Stream, substream};

use super::buffer::ReplayBatch;
use super::mixer::{Mixer, MixerShape};
use super::rmix_config::RmixConfig;

/// What one update measured.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct QStats {
    /// Mean squared TD error.
    pub loss: f64,
    /// Mean Q_tot of the batch.
    pub q_tot: f64,
    /// Mean TD target.
    pub target: f64,
    /// Gradient norm before clipping.
    pub grad_norm: f64,
}

/// One network: agent + mixer in one store.
struct Net {
    store: ParamStore,
    agent: QNet,
    mixer: Mixer,
}

impl Net {
    fn new(seed: u64, spec: FeatureSpec, shape: &MixerShape, cfg: &RmixConfig) -> NnResult<Self> {
        let mut store = ParamStore::new(substream(seed, Stream::Learn, 0));
        let agent = QNet::new(&mut store, "agent", spec, &cfg.agent)?;
        let mixer = Mixer::new(&mut store, "mixer", shape.clone())?;
        Ok(Self { store, agent, mixer })
    }
}

/// The trainable RMIX / VDN / CIHRL value networks.
pub struct QLearner {
    cfg: RmixConfig,
    online: Net,
    target: Net,
    adam: Adam,
    updates: u64,
}

impl QLearner {
    /// Fresh networks drawn from `seed`'s learning stream for `agents` agents with features `spec`
    /// and global states of `state_dim`.
    pub fn new(
        cfg: &RmixConfig,
        spec: FeatureSpec,
        agents: usize,
        state_dim: usize,
        seed: u64,
    ) -> NnResult<Self> {
        let shape = MixerShape {
            kind: cfg.mixer,
            agents,
            state_dim,
            embed: cfg.mixing_embed_dim,
            hypernet_layers: cfg.hypernet_layers,
            hypernet_embed: cfg.hypernet_embed,
            activation: cfg.activation,
            outer_relu: cfg.outer_relu,
            final_bias: cfg.final_bias,
        };
        let online = Net::new(seed, spec, &shape, cfg)?;
        let target = Net::new(seed, spec, &shape, cfg)?;
        target.store.copy_from(&online.store)?;
        let adam_cfg = AdamConfig { lr: cfg.lr, grad_norm_clip: cfg.grad_norm_clip, ..AdamConfig::default() };
        let adam = Adam::new(&online.store, adam_cfg)?;
        Ok(Self { cfg: cfg.clone(), online, target, adam, updates: 0 })
    }

    /// The online agent network (shares its tensors with the learner: updates show through).
    pub fn agent(&self) -> &QNet {
        &self.online.agent
    }

    /// The online mixer.
    pub fn mixer(&self) -> &Mixer {
        &self.online.mixer
    }

    /// The online parameters.
    pub fn store(&self) -> &ParamStore {
        &self.online.store
    }

    /// The target parameters.
    pub fn target_store(&self) -> &ParamStore {
        &self.target.store
    }

    /// Updates taken.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Q_tot of `batch` (online networks), `[size]`.
    pub fn q_tot(&self, batch: &ReplayBatch) -> NnResult<Tensor> {
        let (b, n, f) = self.dims(batch);
        let q = self.online.agent.forward(&matrix(&batch.features, b * n, f)?)?;
        let chosen = (q * one_hot(&batch.actions, self.online.agent.spec().actions)?)?.sum(1)?;
        let s = matrix(&batch.state, b, batch.state.len() / b.max(1))?;
        self.online.mixer.forward(&chosen.reshape((b, n))?, &s)
    }

    fn dims(&self, batch: &ReplayBatch) -> (usize, usize, usize) {
        let b = batch.size.max(1);
        (b, batch.actions.len() / b, self.online.agent.spec().dim())
    }

    /// The TD targets of `batch`, `[size]` (no gradient).
    pub fn targets(&self, batch: &ReplayBatch) -> NnResult<Tensor> {
        let (b, n, f) = self.dims(batch);
        let a = self.online.agent.spec().actions;
        let next = matrix(&batch.next_features, b * n, f)?;
        let q_target = self.target.agent.forward(&next)?;
        let pick_from = if self.cfg.double_q { self.online.agent.forward(&next)? } else { q_target.clone() };
        let best: Vec<u32> = pick_from.to_vec2::<f32>()?.iter().map(|row| argmax(row) as u32).collect();
        let chosen = (q_target * one_hot(&best, a)?)?.sum(1)?.reshape((b, n))?;
        let s_next = matrix(&batch.next_state, b, batch.next_state.len() / b)?;
        let q_next = self.target.mixer.forward(&chosen, &s_next)?;
        let not_done = (vector(&batch.done)?.affine(-1.0, 1.0))?;
        let y = (vector(&batch.reward)? + (q_next * not_done)?.affine(self.cfg.gamma, 0.0)?)?;
        Ok(y.detach())
    }

    /// One TD update on `batch`, then the target update.
    pub fn update(&mut self, batch: &ReplayBatch) -> NnResult<QStats> {
        let y = self.targets(batch)?;
        let q = self.q_tot(batch)?;
        let loss = (&q - &y)?.sqr()?.mean_all()?;
        let stats = QStats {
            loss: scalar(&loss)?,
            q_tot: scalar(&q.mean_all()?)?,
            target: scalar(&y.mean_all()?)?,
            grad_norm: self.adam.backward_step(&loss)?,
        };
        self.updates += 1;
        let t = self.cfg.target_update_interval_or_tau;
        if t < 1.0 {
            self.target.store.blend_from(&self.online.store, t)?;
        } else if self.updates.is_multiple_of((t as u64).max(1)) {
            self.target.store.copy_from(&self.online.store)?;
        }
        Ok(stats)
    }

    /// Writes the online network to `path` (what policies load); `state` adds the target network
    /// and the optimiser beside it as `NAME.target.safetensors` and `NAME.adam.safetensors`.
    pub fn save(&self, path: &Path, state: bool) -> NnResult<()> {
        self.online.store.save(path)?;
        if state {
            self.target.store.save(&side_path(path, "target"))?;
            self.adam.save(&side_path(path, "adam"))?;
        }
        Ok(())
    }

    /// Reads what [`QLearner::save`] wrote with `state` (for `--resume`); `updates` is restored
    /// from the optimiser's step count.
    pub fn load(&mut self, path: &Path) -> NnResult<()> {
        self.online.store.load(path)?;
        self.target.store.load(&side_path(path, "target"))?;
        self.adam.load(&side_path(path, "adam"))?;
        self.updates = self.adam.steps();
        Ok(())
    }
}

/// `dir/NAME.safetensors` -> `dir/NAME.KIND.safetensors`.
pub fn side_path(path: &Path, kind: &str) -> std::path::PathBuf {
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!("{stem}.{kind}.safetensors"))
}

/// `[len, width]` one-hot rows of `idx`.
fn one_hot(idx: &[u32], width: usize) -> NnResult<Tensor> {
    let mut data = vec![0f32; idx.len() * width];
    for (r, &k) in idx.iter().enumerate() {
        if (k as usize) < width {
            data[r * width + k as usize] = 1.0;
        }
    }
    matrix(&data, idx.len(), width)
}
