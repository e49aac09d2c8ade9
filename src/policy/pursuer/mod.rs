//! The PPO pursuer: its observation and reward ([`Features`], [`pursuer_reward`]), its networks
//! ([`PursuerNet`] for training, [`DensePolicy`] for acting), and [`PpoPursuer`], the
//! [`PursuerPolicy`] that plays a trained checkpoint with its mean (deterministic) action.
//!
//! A checkpoint is `NAME.safetensors` plus the resolved config of its training run as `NAME.toml`;
//! the network's shape is read from that file's `[ppo.net]`. The shipped checkpoint
//! (`models/pursuer.*`) is embedded in the binary, so `pursuer.checkpoint = "builtin"` works from
//! any working directory.

mod features;
mod net;

pub use features::{Features, PursuerRewardConfig, pursuer_clearance, pursuer_reward, ray_cast};
pub use net::{
    ACTION_DIM, DenseMlp, DensePolicy, PursuerNet, PursuerNetConfig, action_to_accel, gaussian_log_prob,
};

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::env::{PursuerPolicy, PursuerView};
use crate::math::Vec2;
use crate::nn::{NnError, NnResult, checkpoint_config_path};
use crate::rng::{Stream, substream};

/// The shipped checkpoint's weights (`models/pursuer.safetensors`).
pub const BUILTIN_WEIGHTS: &[u8] = include_bytes!("../../../models/pursuer.safetensors");
/// The shipped checkpoint's training config (`models/pursuer.toml`).
pub const BUILTIN_CONFIG: &str = include_str!("../../../models/pursuer.toml");

/// The typed header of a pursuer checkpoint: the `[checkpoint]` table `rally train-pursuer`
/// appends to `NAME.toml` after the run's resolved config.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PursuerCheckpointHeader {
    /// The network's shape.
    pub net: PursuerNetConfig,
}

impl PursuerCheckpointHeader {
    /// The header as the `[checkpoint]` TOML tables, to append to a run config's text.
    pub fn to_toml(&self) -> String {
        #[derive(serde::Serialize)]
        struct Wrap<'a> {
            checkpoint: &'a PursuerCheckpointHeader,
        }
        toml::to_string(&Wrap { checkpoint: self }).unwrap_or_default()
    }
}

/// The network shape a checkpoint's config text names: its header, or (a checkpoint written
/// before headers) its run config's `[ppo.net]`, defaults where it has none.
pub fn net_config_of(toml_text: &str, path: &Path) -> NnResult<PursuerNetConfig> {
    #[derive(serde::Deserialize)]
    struct File {
        checkpoint: Option<PursuerCheckpointHeader>,
        #[serde(default)]
        ppo: Ppo,
    }
    #[derive(Default, serde::Deserialize)]
    struct Ppo {
        #[serde(default)]
        net: PursuerNetConfig,
    }
    let bad = |reason: String| NnError::Checkpoint { path: path.to_path_buf(), reason };
    let file: File = toml::from_str(toml_text).map_err(|e| bad(format!("its config does not read: {e}")))?;
    Ok(file.checkpoint.map_or(file.ppo.net, |h| h.net))
}

/// A loaded checkpoint, shared by the pursuers of a run.
#[derive(Clone, Debug)]
pub struct PursuerCheckpoint {
    policy: Arc<DensePolicy>,
}

impl PursuerCheckpoint {
    /// `"builtin"` or `""`: the embedded checkpoint; else the `.safetensors` file at `spec` with
    /// its `.toml` beside it. Errors name the file and, for a misfit, the tensor.
    pub fn load(spec: &str) -> NnResult<Self> {
        if spec.is_empty() || spec == "builtin" {
            return Self::from_parts(
                BUILTIN_WEIGHTS,
                BUILTIN_CONFIG,
                Path::new("builtin:models/pursuer.safetensors"),
            );
        }
        let path = PathBuf::from(spec);
        let cfg_path = checkpoint_config_path(&path);
        let text = std::fs::read_to_string(&cfg_path).map_err(|e| NnError::Checkpoint {
            path: path.clone(),
            reason: format!("cannot read its config {}: {e}", cfg_path.display()),
        })?;
        let bytes = std::fs::read(&path)
            .map_err(|e| NnError::Checkpoint { path: path.clone(), reason: format!("cannot read: {e}") })?;
        Self::from_parts(&bytes, &text, &path)
    }

    /// A checkpoint from the bytes of its weights and the text of its config.
    pub fn from_parts(weights: &[u8], config: &str, path: &Path) -> NnResult<Self> {
        let net_cfg = net_config_of(config, path)?;
        let net = PursuerNet::new(&net_cfg, substream(0, Stream::Learn, 0))?;
        net.load_bytes(weights, path)?;
        Ok(Self { policy: Arc::new(net.dense()?) })
    }

    /// From a network being trained.
    pub fn from_net(net: &PursuerNet) -> NnResult<Self> {
        Ok(Self { policy: Arc::new(net.dense()?) })
    }

    /// The weights.
    pub fn policy(&self) -> &Arc<DensePolicy> {
        &self.policy
    }

    /// A pursuer playing this checkpoint.
    pub fn pursuer(&self) -> PpoPursuer {
        PpoPursuer::new(self.policy.clone())
    }
}

/// Plays a [`DensePolicy`] with its mean action.
#[derive(Clone, Debug)]
pub struct PpoPursuer {
    policy: Arc<DensePolicy>,
    features: Features,
    obs: Vec<f32>,
    scratch: (Vec<f32>, Vec<f32>),
}

impl PpoPursuer {
    /// A pursuer for `policy`.
    pub fn new(policy: Arc<DensePolicy>) -> Self {
        Self { policy, features: Features::new(), obs: Vec::new(), scratch: Default::default() }
    }

    /// The mean action (before clipping and scaling) for `view`.
    pub fn mean_action(&mut self, view: &PursuerView<'_>) -> [f32; ACTION_DIM] {
        self.features.observe(view, &self.policy.net, &mut self.obs);
        self.policy.mean(&self.obs, &mut self.scratch)
    }
}

impl PursuerPolicy for PpoPursuer {
    fn act(&mut self, view: &PursuerView<'_>) -> Vec2 {
        let a = self.mean_action(view);
        action_to_accel(&a, view.config.max_accel)
    }
}

#[cfg(test)]
mod tests;
