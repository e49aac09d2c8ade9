//! [`Adam`] (Kingma & Ba, no weight decay) with global gradient-norm clipping, and its state
//! (moments and step count) saved beside a checkpoint so `--resume` continues exactly.
//!
//! Candle's `AdamW` keeps its moments private, so a resumed run would restart them from zero;
//! this one is the same update with the state exposed.

use crate::check::config_section;
use std::collections::BTreeMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor, Var, backprop::GradStore};
use serde::{Deserialize, Serialize};

use super::params::{load_tensors, save_tensors};
use super::{NnError, NnResult, ParamStore, scalar};

config_section! {
    /// Adam's settings (PyTorch's names and defaults, plus the clipping threshold).
    #[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    pub struct AdamConfig {
        /// Learning rate; 3e-4 is the usual PPO value.
        pub lr: f64 = 3e-4,
        /// First-moment decay, 0.9.
        pub beta1: f64 = 0.9,
        /// Second-moment decay, 0.999.
        pub beta2: f64 = 0.999,
        /// Denominator term, 1e-8 (PPO implementations often use 1e-5).
        pub eps: f64 = 1e-8,
        /// Global L2 norm the gradient is scaled down to when larger; <= 0 disables clipping.
        pub grad_norm_clip: f64 = 0.0,
    }
}

/// Adam over the variables of one [`ParamStore`].
pub struct Adam {
    params: Vec<(String, Var)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    step: u64,
    config: AdamConfig,
}

impl Adam {
    /// An optimiser for every variable of `store`, with zero moments.
    pub fn new(store: &ParamStore, config: AdamConfig) -> NnResult<Self> {
        let params: Vec<(String, Var)> = store.named().map(|(n, v)| (n.to_string(), v.clone())).collect();
        let zeros = |v: &Var| Tensor::zeros(v.shape(), DType::F32, &Device::Cpu);
        let m = params.iter().map(|(_, v)| zeros(v)).collect::<Result<Vec<_>, _>>()?;
        let v = params.iter().map(|(_, v)| zeros(v)).collect::<Result<Vec<_>, _>>()?;
        Ok(Self { params, m, v, step: 0, config })
    }

    /// The settings.
    pub fn config(&self) -> &AdamConfig {
        &self.config
    }

    /// Changes the learning rate (for schedules).
    pub fn set_lr(&mut self, lr: f64) {
        self.config.lr = lr;
    }

    /// Updates taken so far.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// Back-propagates `loss` and takes one step; returns the gradient norm before clipping.
    pub fn backward_step(&mut self, loss: &Tensor) -> NnResult<f64> {
        let grads = loss.backward()?;
        self.step(&grads)
    }

    /// The global L2 norm of the gradients of this optimiser's variables.
    pub fn grad_norm(&self, grads: &GradStore) -> NnResult<f64> {
        let mut sum = 0.0;
        for (_, var) in &self.params {
            if let Some(g) = grads.get(var) {
                sum += scalar(&g.sqr()?.sum_all()?)?;
            }
        }
        Ok(sum.sqrt())
    }

    /// One Adam step from `grads` (clipped first); returns the gradient norm before clipping.
    pub fn step(&mut self, grads: &GradStore) -> NnResult<f64> {
        let norm = self.grad_norm(grads)?;
        let clip = self.config.grad_norm_clip;
        let factor = if clip > 0.0 && norm > clip { clip / (norm + 1e-6) } else { 1.0 };
        self.step += 1;
        let AdamConfig { lr, beta1, beta2, eps, .. } = self.config;
        let t = self.step as i32;
        let (bias1, bias2) = (1.0 - beta1.powi(t), 1.0 - beta2.powi(t));
        for (k, (_, var)) in self.params.iter().enumerate() {
            let Some(g) = grads.get(var) else { continue };
            let g = if factor < 1.0 { (g * factor)? } else { g.clone() };
            let m = ((&self.m[k] * beta1)? + (&g * (1.0 - beta1))?)?;
            let v = ((&self.v[k] * beta2)? + (g.sqr()? * (1.0 - beta2))?)?;
            let update = ((&m / bias1)? / ((&v / bias2)?.sqrt()? + eps)?)?;
            var.set(&(var.as_tensor() - (update * lr)?)?.detach())?;
            self.m[k] = m.detach();
            self.v[k] = v.detach();
        }
        Ok(norm)
    }

    /// Writes the moments and the step count to `path` (safetensors) atomically.
    pub fn save(&self, path: &Path) -> NnResult<()> {
        let mut tensors = BTreeMap::new();
        for (k, (name, _)) in self.params.iter().enumerate() {
            tensors.insert(format!("m.{name}"), self.m[k].clone());
            tensors.insert(format!("v.{name}"), self.v[k].clone());
        }
        tensors.insert("step".to_string(), Tensor::new(&[self.step as f64], &Device::Cpu)?);
        save_tensors(path, &tensors)
    }

    /// Reads the state written by [`Adam::save`] for the same network.
    pub fn load(&mut self, path: &Path) -> NnResult<()> {
        let mut tensors = load_tensors(path)?;
        let bad = |reason: String| NnError::Checkpoint { path: path.to_path_buf(), reason };
        let step =
            tensors.remove("step").ok_or_else(|| bad("has no `step` (not an optimiser state)".into()))?;
        let mut m = Vec::with_capacity(self.params.len());
        let mut v = Vec::with_capacity(self.params.len());
        for (name, var) in &self.params {
            for (key, out) in [(format!("m.{name}"), &mut m), (format!("v.{name}"), &mut v)] {
                let t = tensors.remove(&key).ok_or_else(|| bad(format!("has no tensor `{key}`")))?;
                if t.dims() != var.dims() {
                    return Err(bad(format!(
                        "tensor `{key}` has shape {:?}, expected {:?}",
                        t.dims(),
                        var.dims()
                    )));
                }
                out.push(t.to_dtype(DType::F32)?);
            }
        }
        if let Some(extra) = tensors.keys().min() {
            return Err(bad(format!("holds tensor `{extra}` that this optimiser does not have")));
        }
        (self.m, self.v, self.step) = (m, v, scalar(&step)? as u64);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::vector;
    use crate::rng::{Stream, substream};

    fn one_param(value: &[f32]) -> (ParamStore, Tensor) {
        let mut store = ParamStore::new(substream(0, Stream::Learn, 0));
        let w = store.constant("w", &[value.len()], 0.0).unwrap();
        store.named().next().unwrap().1.set(&vector(value).unwrap()).unwrap();
        (store, w)
    }

    #[test]
    fn first_step_moves_each_parameter_by_lr_against_the_gradient_sign() {
        // loss = w . x, so grad = x; step 1: m_hat = x, v_hat = x^2, update = lr * x / (|x| + eps).
        let (store, w) = one_param(&[1.0, -2.0]);
        let mut adam = Adam::new(&store, AdamConfig { lr: 0.1, ..AdamConfig::default() }).unwrap();
        let x = vector(&[3.0, -4.0]).unwrap();
        let norm = adam.backward_step(&(&w * &x).unwrap().sum_all().unwrap()).unwrap();
        assert!((norm - 5.0).abs() < 1e-6, "|(3, -4)| = 5, got {norm}");
        let now = store.snapshot()["w"].to_vec1::<f32>().unwrap();
        assert!((now[0] - 0.9).abs() < 1e-6 && (now[1] - (-1.9)).abs() < 1e-6, "{now:?}");
    }

    #[test]
    fn clipping_scales_the_gradient_and_adam_converges_on_a_quadratic() {
        // (w - 3)^2 from w = 0: the gradient -6 is clipped to norm 1 but Adam still converges.
        let (store, w) = one_param(&[0.0]);
        let config = AdamConfig { lr: 0.05, grad_norm_clip: 1.0, ..AdamConfig::default() };
        let mut adam = Adam::new(&store, config).unwrap();
        let first = adam.backward_step(&(&w - 3.0).unwrap().sqr().unwrap().sum_all().unwrap()).unwrap();
        assert!((first - 6.0).abs() < 1e-5);
        for _ in 0..400 {
            adam.backward_step(&(&w - 3.0).unwrap().sqr().unwrap().sum_all().unwrap()).unwrap();
        }
        let now = store.snapshot()["w"].to_vec1::<f32>().unwrap()[0];
        assert!((now - 3.0).abs() < 0.05, "w = {now}");
    }

    #[test]
    fn state_round_trip_resumes_identically() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("adam.safetensors");
        let run = |steps: usize, resume: Option<&Path>, save: bool| {
            let (store, w) = one_param(&[0.5, 0.5]);
            let mut adam = Adam::new(&store, AdamConfig { lr: 0.01, ..AdamConfig::default() }).unwrap();
            if let Some(p) = resume {
                adam.load(p).unwrap();
                store.load(&p.with_extension("params")).unwrap();
            }
            for _ in 0..steps {
                adam.backward_step(&(&w * &w).unwrap().sum_all().unwrap()).unwrap();
            }
            if save {
                adam.save(&path).unwrap();
                store.save(&path.with_extension("params")).unwrap();
            }
            store.snapshot()["w"].to_vec1::<f32>().unwrap()
        };
        let straight = run(6, None, false);
        run(3, None, true);
        assert_eq!(run(3, Some(&path), false), straight);
    }
}
