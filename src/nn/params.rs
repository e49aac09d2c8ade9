//! [`ParamStore`]: the named, trainable tensors of one network, drawn from a seeded stream, with
//! hard and soft copies (target networks) and safetensors checkpoints.
//!
//! A checkpoint is `NAME.safetensors` plus the resolved config of the run that trained it as
//! `NAME.toml` beside it ([`checkpoint_config_path`]). Loading is strict: every tensor the network
//! has must be in the file with the same shape, and the file may hold nothing else, so a
//! checkpoint of another network or another config fails with the name of the first tensor that
//! does not fit instead of running with half-loaded weights.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::Linear;
use rand::RngExt;

use crate::fsio::write_atomic;
use crate::rng::Rng;

use super::{NnError, NnResult};

/// The trainable tensors of a network, by name (`"actor.0.weight"`), in name order.
pub struct ParamStore {
    vars: BTreeMap<String, Var>,
    rng: Rng,
}

impl std::fmt::Debug for ParamStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ParamStore").field("tensors", &self.vars.len()).field("params", &self.len()).finish()
    }
}

impl ParamStore {
    /// An empty store whose initial values come from `rng` (pass a named stream, e.g.
    /// `rng::substream(seed, Stream::Learn, k)`).
    pub fn new(rng: Rng) -> Self {
        Self { vars: BTreeMap::new(), rng }
    }

    /// A linear layer `input -> output` with PyTorch's default initialisation,
    /// weights and bias `U(-1/sqrt(input), 1/sqrt(input))`.
    pub fn linear(&mut self, name: &str, input: usize, output: usize) -> NnResult<Linear> {
        self.linear_scaled(name, input, output, 1.0)
    }

    /// A linear layer whose default initialisation is multiplied by `scale` (e.g. 0.01 for a
    /// policy head, so the initial policy is near uniform / zero mean).
    pub fn linear_scaled(&mut self, name: &str, input: usize, output: usize, scale: f32) -> NnResult<Linear> {
        let bound = scale / (input.max(1) as f32).sqrt();
        let weight = self.uniform(&format!("{name}.weight"), &[output, input], bound)?;
        let bias = self.uniform(&format!("{name}.bias"), &[output], bound)?;
        Ok(Linear::new(weight, Some(bias)))
    }

    /// A tensor of the given shape filled with `value` (e.g. a log standard deviation).
    pub fn constant(&mut self, name: &str, shape: &[usize], value: f32) -> NnResult<Tensor> {
        let n: usize = shape.iter().product();
        self.insert(name, Tensor::from_vec(vec![value; n], shape, &Device::Cpu)?)
    }

    fn uniform(&mut self, name: &str, shape: &[usize], bound: f32) -> NnResult<Tensor> {
        let n: usize = shape.iter().product();
        let data: Vec<f32> = (0..n).map(|_| self.rng.random_range(-bound..=bound)).collect();
        self.insert(name, Tensor::from_vec(data, shape, &Device::Cpu)?)
    }

    fn insert(&mut self, name: &str, value: Tensor) -> NnResult<Tensor> {
        if self.vars.contains_key(name) {
            return Err(candle_core::Error::Msg(format!("parameter `{name}` defined twice")).into());
        }
        let var = Var::from_tensor(&value)?;
        let tensor = var.as_tensor().clone();
        self.vars.insert(name.to_string(), var);
        Ok(tensor)
    }

    /// The trainable variables, in name order.
    pub fn vars(&self) -> Vec<Var> {
        self.vars.values().cloned().collect()
    }

    /// `(name, variable)` pairs in name order.
    pub fn named(&self) -> impl Iterator<Item = (&str, &Var)> {
        self.vars.iter().map(|(k, v)| (k.as_str(), v))
    }

    /// The number of scalar parameters.
    pub fn len(&self) -> usize {
        self.vars.values().map(|v| v.elem_count()).sum()
    }

    /// Whether the store holds no tensor.
    pub fn is_empty(&self) -> bool {
        self.vars.is_empty()
    }

    /// Copies every tensor of `source` into this store (a hard target-network update). Both
    /// stores must describe the same network.
    pub fn copy_from(&self, source: &ParamStore) -> NnResult<()> {
        self.blend_from(source, 1.0)
    }

    /// Soft update `theta <- tau * theta_source + (1 - tau) * theta` (Polyak averaging of a target
    /// network; tau in [0, 1], 1 is a hard copy).
    pub fn blend_from(&self, source: &ParamStore, tau: f64) -> NnResult<()> {
        for (name, var) in &self.vars {
            let src = source.vars.get(name).ok_or_else(|| {
                NnError::Candle(candle_core::Error::Msg(format!("source network has no `{name}`")))
            })?;
            let next = if tau >= 1.0 {
                src.as_tensor().detach()
            } else {
                ((src.as_tensor() * tau)? + (var.as_tensor() * (1.0 - tau))?)?.detach()
            };
            var.set(&next)?;
        }
        Ok(())
    }

    /// The values of every tensor (detached copies), by name.
    pub fn snapshot(&self) -> BTreeMap<String, Tensor> {
        self.vars.iter().map(|(k, v)| (k.clone(), v.as_tensor().detach())).collect()
    }

    /// Writes the tensors as safetensors to `path` atomically.
    pub fn save(&self, path: &Path) -> NnResult<()> {
        save_tensors(path, &self.snapshot())
    }

    /// Reads `path` into this store; every tensor must be present with the same shape and the file
    /// may hold no other tensor.
    pub fn load(&self, path: &Path) -> NnResult<()> {
        let tensors = load_tensors(path)?;
        self.load_from(path, tensors, None)
    }

    /// Reads safetensors `bytes` (e.g. a checkpoint embedded with `include_bytes!`; `path` names
    /// it in errors). With `prefix`, only the file's tensors whose names start with it count:
    /// every tensor of this store must be among them, and no other tensor may carry the prefix
    /// (a policy loads the `agent.` part of a checkpoint that also holds its training mixer).
    pub fn load_bytes(&self, path: &Path, bytes: &[u8], prefix: Option<&str>) -> NnResult<()> {
        let bad = |reason: String| NnError::Checkpoint { path: path.to_path_buf(), reason };
        let tensors = candle_core::safetensors::load_buffer(bytes, &Device::Cpu)
            .map_err(|e| bad(format!("is not a valid safetensors file: {e}")))?;
        self.load_from(path, tensors, prefix)
    }

    fn load_from(
        &self,
        path: &Path,
        mut tensors: HashMap<String, Tensor>,
        prefix: Option<&str>,
    ) -> NnResult<()> {
        if let Some(p) = prefix {
            tensors.retain(|k, _| k.starts_with(p));
        }
        let bad = |reason: String| NnError::Checkpoint { path: path.to_path_buf(), reason };
        for (name, var) in &self.vars {
            let value = tensors.remove(name).ok_or_else(|| {
                bad(format!("has no tensor `{name}` (is it a checkpoint of this network?)"))
            })?;
            if value.dims() != var.dims() {
                return Err(bad(format!(
                    "tensor `{name}` has shape {:?}, the network expects {:?} (was it trained with another config?)",
                    value.dims(),
                    var.dims()
                )));
            }
            var.set(&value.to_dtype(DType::F32)?)?;
        }
        if let Some(extra) = tensors.keys().min() {
            return Err(bad(format!("holds tensor `{extra}` that this network does not have")));
        }
        Ok(())
    }
}

/// Writes named tensors as safetensors to `path` atomically (temp file + rename).
pub fn save_tensors(path: &Path, tensors: &BTreeMap<String, Tensor>) -> NnResult<()> {
    let bad = |reason: String| NnError::Checkpoint { path: path.to_path_buf(), reason };
    let views: Vec<(&str, &Tensor)> = tensors.iter().map(|(k, v)| (k.as_str(), v)).collect();
    let bytes = safetensors::serialize(views, None).map_err(|e| bad(format!("cannot encode: {e}")))?;
    write_atomic(path, &bytes).map_err(|e| bad(format!("cannot write: {e}")))
}

/// Reads every tensor of a safetensors file.
pub fn load_tensors(path: &Path) -> NnResult<HashMap<String, Tensor>> {
    let bad = |reason: String| NnError::Checkpoint { path: path.to_path_buf(), reason };
    let bytes = std::fs::read(path).map_err(|e| bad(format!("cannot read: {e}")))?;
    candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)
        .map_err(|e| bad(format!("is not a valid safetensors file: {e}")))
}

/// The config file that sits beside a checkpoint: `models/pursuer.safetensors` ->
/// `models/pursuer.toml`.
pub fn checkpoint_config_path(checkpoint: &Path) -> PathBuf {
    checkpoint.with_extension("toml")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Stream, substream};

    fn store(seed: u64) -> ParamStore {
        let mut s = ParamStore::new(substream(seed, Stream::Learn, 0));
        s.linear("a", 3, 4).unwrap();
        s.constant("log_std", &[2], -0.5).unwrap();
        s
    }

    fn values(s: &ParamStore) -> Vec<Vec<f32>> {
        s.snapshot().values().map(|t| t.flatten_all().unwrap().to_vec1::<f32>().unwrap()).collect()
    }

    #[test]
    fn same_seed_same_parameters_and_bounds_hold() {
        let (a, b, c) = (store(1), store(1), store(2));
        assert_eq!(values(&a), values(&b));
        assert_ne!(values(&a), values(&c));
        assert_eq!(a.len(), 3 * 4 + 4 + 2);
        let bound = 1.0 / 3f32.sqrt();
        for v in values(&a).iter().flatten().filter(|v| **v != -0.5) {
            assert!(v.abs() <= bound, "{v} outside +-{bound}");
        }
    }

    #[test]
    fn soft_update_is_the_polyak_average() {
        let (target, source) = (store(1), store(2));
        let (t0, s0) = (values(&target), values(&source));
        target.blend_from(&source, 0.25).unwrap();
        for ((t, s), now) in
            t0.iter().flatten().zip(s0.iter().flatten()).zip(values(&target).iter().flatten())
        {
            assert!((now - (0.25 * s + 0.75 * t)).abs() < 1e-6);
        }
        target.copy_from(&source).unwrap();
        assert_eq!(values(&target), s0);
    }

    #[test]
    fn save_load_round_trip_and_strict_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("net.safetensors");
        let a = store(1);
        a.save(&path).unwrap();
        let b = store(2);
        b.load(&path).unwrap();
        assert_eq!(values(&a), values(&b));

        let mut wider = ParamStore::new(substream(0, Stream::Learn, 0));
        wider.linear("a", 5, 4).unwrap();
        wider.constant("log_std", &[2], 0.0).unwrap();
        let err = wider.load(&path).unwrap_err().to_string();
        assert!(err.contains("`a.weight` has shape [4, 3], the network expects [4, 5]"), "{err}");

        let mut fewer = ParamStore::new(substream(0, Stream::Learn, 0));
        fewer.linear("a", 3, 4).unwrap();
        let err = fewer.load(&path).unwrap_err().to_string();
        assert!(err.contains("holds tensor `log_std`"), "{err}");

        std::fs::write(&path, b"\x08\x00\x00\x00\x00\x00\x00\x00garbage!").unwrap();
        let err = a.load(&path).unwrap_err().to_string();
        assert!(err.contains("is not a valid safetensors file"), "{err}");
        assert!(err.starts_with(&format!("checkpoint {}", path.display())), "{err}");
    }
}
