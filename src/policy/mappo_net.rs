//! The networks of the MAPPO goal policies ([`MappoNet`]) and their checkpoints: a shared actor
//! over the agent's features (o_i and its current goal, the [`FeatureSpec`] layout of the goal
//! networks without the heard-goal histogram), for `cihrl-consensus` a message encoder whose
//! 64-d messages the agent's neighbours pool (the mean over `reach`) into the actor's input and a
//! consensus head that infers the neighbours' anchor choices from the same input (in the spirit
//! of CIHRL's ConsMAC-A), and a centralised critic V(s) over the global state (training only).
//!
//! A checkpoint is `NAME.safetensors` with `NAME.toml` beside it: the run config followed by the
//! `[checkpoint]` table ([`MappoHeader`]) that fixes the shapes.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::env::EnvConfig;
use crate::nn::{Activation, D, Mlp, NnResult, ParamStore, Tensor};
use crate::rng::Rng;

use super::checkpoint::{PolicyError, run_spec};
use super::qnet::{ActionKind, FeatureSpec, QNetConfig};

/// Which MAPPO goal policy.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MappoMethod {
    /// Plain MAPPO: shared actor over o_i, centralised critic (CIHRL's "MAPPO + low level" row).
    #[default]
    Mappo,
    /// MAPPO with learned consensus messages pooled from the neighbours (CIHRL's CI-HRL row).
    CihrlConsensus,
}

impl MappoMethod {
    /// The policy name (`--policy`) and the checkpoint's file stem.
    pub fn name(self) -> &'static str {
        match self {
            MappoMethod::Mappo => "mappo",
            MappoMethod::CihrlConsensus => "cihrl-consensus",
        }
    }
}

/// What fixes a MAPPO network's shapes: the `[checkpoint]` table of its `NAME.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MappoHeader {
    /// Plain or with consensus messages.
    pub method: MappoMethod,
    /// The actor's feature layout (goals as actions, no heard-goal histogram).
    pub spec: FeatureSpec,
    /// Hidden widths of every MLP.
    pub hidden: Vec<usize>,
    /// Message width (cihrl-consensus).
    pub message_dim: usize,
    /// Width of the global state s the critic reads (fixed by the training swarm's size).
    pub state_dim: usize,
}

impl MappoHeader {
    /// The header of a network for `env` (its goal grid, targets and rays) and a state of `state_dim`.
    pub fn for_run(
        method: MappoMethod,
        env: &EnvConfig,
        hidden: &[usize],
        message_dim: usize,
        state_dim: usize,
    ) -> Self {
        let agent = QNetConfig { messages: false, agent_id: false, ..QNetConfig::default() };
        Self {
            method,
            spec: run_spec(ActionKind::Goals, env, 1, &agent),
            hidden: hidden.to_vec(),
            message_dim,
            state_dim,
        }
    }

    /// The header as `[checkpoint]` TOML, to append to a run config's text.
    pub fn to_toml(&self) -> String {
        #[derive(Serialize)]
        struct Wrap<'a> {
            checkpoint: &'a MappoHeader,
        }
        toml::to_string(&Wrap { checkpoint: self }).unwrap_or_default()
    }

    /// The header in the checkpoint config text `text`.
    pub fn read(text: &str) -> Result<Self, String> {
        #[derive(Deserialize)]
        struct File {
            checkpoint: Option<MappoHeader>,
        }
        let file: File = toml::from_str(text).map_err(|e| format!("its config does not read: {e}"))?;
        file.checkpoint
            .ok_or_else(|| "its config has no [checkpoint] table (not a MAPPO checkpoint)".to_string())
    }
}

/// Actor, optional message encoder and consensus head, and critic, in one parameter store.
#[derive(Debug)]
pub struct MappoNet {
    header: MappoHeader,
    store: ParamStore,
    message: Option<Mlp>,
    consensus: Option<Mlp>,
    actor: Mlp,
    critic: Mlp,
}

impl MappoNet {
    /// A fresh network drawn from `rng` (tanh between layers; the actor's last layer at 0.01
    /// scale so the initial policy is near uniform, the MAPPO initialisation).
    pub fn new(header: MappoHeader, rng: Rng) -> NnResult<Self> {
        let mut store = ParamStore::new(rng);
        let d = header.spec.dim();
        let goals = header.spec.actions;
        let h = &header.hidden;
        let consensus = header.method == MappoMethod::CihrlConsensus;
        let m = if consensus { header.message_dim } else { 0 };
        let message = if consensus {
            Some(Mlp::new(&mut store, "message", d, h, header.message_dim, Activation::Tanh, 1.0)?)
        } else {
            None
        };
        let actor = Mlp::new(&mut store, "actor", d + m, h, goals, Activation::Tanh, 0.01)?;
        let consensus = if consensus {
            Some(Mlp::new(&mut store, "consensus", d + m, h, goals, Activation::Tanh, 1.0)?)
        } else {
            None
        };
        let critic = Mlp::new(&mut store, "critic", header.state_dim, h, 1, Activation::Tanh, 1.0)?;
        Ok(Self { header, store, message, consensus, actor, critic })
    }

    /// The shapes.
    pub fn header(&self) -> &MappoHeader {
        &self.header
    }

    /// The parameters (for the optimiser and checkpoints).
    pub fn store(&self) -> &ParamStore {
        &self.store
    }

    /// The actor's input `[B * n, d (+ message_dim)]` from features `[B, n, d]` and the
    /// row-normalised reach matrices `[B, n, n]` (row i averages the messages agent i hears).
    pub fn actor_input(&self, features: &Tensor, adjacency: &Tensor) -> NnResult<Tensor> {
        let (b, n, d) = features.dims3()?;
        let flat = features.reshape((b * n, d))?;
        let Some(message) = &self.message else {
            return Ok(flat);
        };
        let sent = message.forward(&flat)?.tanh()?.reshape((b, n, self.header.message_dim))?;
        let heard = adjacency.matmul(&sent)?.reshape((b * n, self.header.message_dim))?;
        Ok(Tensor::cat(&[&flat, &heard], D::Minus1)?)
    }

    /// Goal logits `[rows, |G|]` of actor inputs.
    pub fn logits(&self, input: &Tensor) -> NnResult<Tensor> {
        self.actor.forward(input)
    }

    /// The consensus head's logits over the neighbours' goals (cihrl-consensus only).
    pub fn consensus_logits(&self, input: &Tensor) -> NnResult<Option<Tensor>> {
        self.consensus.as_ref().map(|c| c.forward(input)).transpose()
    }

    /// V(s) `[B]` of states `[B, state_dim]`.
    pub fn value(&self, states: &Tensor) -> NnResult<Tensor> {
        Ok(self.critic.forward(states)?.squeeze(1)?)
    }

    /// Writes the weights.
    pub fn save(&self, path: &Path) -> NnResult<()> {
        self.store.save(path)
    }

    /// Reads weights saved by [`MappoNet::save`] (names and shapes checked).
    pub fn load_bytes(&self, path: &Path, bytes: &[u8]) -> NnResult<()> {
        self.store.load_bytes(path, bytes, None)
    }
}

/// The network of the checkpoint `bytes` + `toml` (named `path` in errors) for a run with `env`;
/// refuses a checkpoint of another method or one whose feature layout this run does not give.
pub fn mappo_from_parts(
    method: MappoMethod,
    path: &Path,
    bytes: &[u8],
    toml: &str,
    env: &EnvConfig,
) -> Result<MappoNet, PolicyError> {
    let bad = |reason: String| PolicyError::Checkpoint { path: path.to_path_buf(), reason };
    let header = MappoHeader::read(toml).map_err(bad)?;
    if header.method != method {
        return Err(bad(format!("holds a {} network, not a {} one", header.method.name(), method.name())));
    }
    let run = MappoHeader::for_run(method, env, &header.hidden, header.message_dim, header.state_dim).spec;
    let mismatch = [
        ("targets.active", header.spec.targets, run.targets),
        ("sensors.rays", header.spec.rays, run.rays),
        ("the goal grid size (targets.xs x targets.ys)", header.spec.goals, run.goals),
    ]
    .into_iter()
    .find(|(_, a, b)| a != b);
    if let Some((key, a, b)) = mismatch {
        return Err(bad(format!(
            "was trained with {key} = {a}, this run has {b}: train a network for this setting"
        )));
    }
    let net = MappoNet::new(header, crate::rng::substream(0, crate::rng::Stream::Learn, 0))?;
    net.load_bytes(path, bytes)?;
    Ok(net)
}

/// Loads the `method` network from `path` (a `.safetensors` with its `.toml` beside it).
pub fn load_mappo(method: MappoMethod, path: &Path, env: &EnvConfig) -> Result<MappoNet, PolicyError> {
    let bad = |reason: String| PolicyError::Checkpoint { path: path.to_path_buf(), reason };
    let bytes = std::fs::read(path).map_err(|e| bad(format!("cannot read: {e}")))?;
    let cfg_path = crate::nn::checkpoint_config_path(path);
    let toml = std::fs::read_to_string(&cfg_path)
        .map_err(|e| bad(format!("cannot read its config {}: {e}", cfg_path.display())))?;
    mappo_from_parts(method, path, &bytes, &toml, env)
}
