//! Loading a trained agent network for a policy: the RMIX role network and the CIHRL goal
//! network, from a checkpoint (`NAME.safetensors` + the training run's resolved config in
//! `NAME.toml`) or from the shipped `models/rmix.*` / `models/cihrl.*` embedded in the binary,
//! so `rally eval` works from any directory.
//!
//! The checkpoint's config fixes the network's shape and feature layout; a run whose
//! observation differs (another number of active targets, rays, grid points, roles) is refused
//! with an error naming the key, rather than fed features the network never saw.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::decision::Role;
use crate::env::EnvConfig;
use crate::llm::LlmError;
use crate::nn::{NnError, ParamStore};
use crate::rng::{Stream, substream};
use crate::world::{SensorConfig, TargetConfig, UavConfig};

use super::PolicyConfig;
use super::qnet::{ActionKind, FeatureScale, FeatureSpec, QNet, QNetConfig};

/// The shipped RMIX role network (trained by the `rally train-rmix` command in models/README.md).
pub const SHIPPED_RMIX: (&[u8], &str) =
    (include_bytes!("../../models/rmix.safetensors"), include_str!("../../models/rmix.toml"));

/// The shipped CIHRL goal network (trained by the `rally train-cihrl` command in models/README.md).
pub const SHIPPED_CIHRL: (&[u8], &str) =
    (include_bytes!("../../models/cihrl.safetensors"), include_str!("../../models/cihrl.toml"));

/// What can go wrong building a policy.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// The LLM backend could not be set up.
    #[error(transparent)]
    Llm(#[from] LlmError),
    /// A trained network could not be loaded or does not fit this run.
    #[error("{path}: {reason}")]
    Checkpoint {
        /// The checkpoint (or `models/... (built in)`).
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

impl From<NnError> for PolicyError {
    fn from(e: NnError) -> Self {
        match e {
            NnError::Checkpoint { path, reason } | NnError::Model { path, reason } => {
                PolicyError::Checkpoint { path, reason }
            }
            other => PolicyError::Checkpoint { path: PathBuf::new(), reason: other.to_string() },
        }
    }
}

/// The feature layout a run with `env` and `roles` roles gives the network of `kind`.
pub fn run_spec(kind: ActionKind, env: &EnvConfig, roles: usize, agent: &QNetConfig) -> FeatureSpec {
    let t = &env.world.targets;
    let goals = t.xs.len() * t.ys.len();
    FeatureSpec {
        kind,
        targets: t.active,
        rays: env.world.sensors.rays,
        goals,
        agents: agent.agent_id.then_some(env.world.uav.count),
        actions: match kind {
            ActionKind::Roles => Role::set(roles).len(),
            ActionKind::Goals => goals,
        },
        messages: agent.messages,
    }
}

/// The observation scales of `env`.
pub fn run_scale(env: &EnvConfig) -> FeatureScale {
    FeatureScale { half_width: env.world.arena.half_width, ray_range: env.world.sensors.ray_range }
}

/// The section of a checkpoint's config that holds the trainer of `kind`.
pub fn section(kind: ActionKind) -> &'static str {
    match kind {
        ActionKind::Roles => "rmix",
        ActionKind::Goals => "cihrl",
    }
}

/// Loads the agent network of `kind` from `path` ("" = the shipped one) for a run with `env` and
/// `roles` roles.
pub fn load_agent_net(
    kind: ActionKind,
    path: &str,
    env: &EnvConfig,
    roles: usize,
) -> Result<QNet, PolicyError> {
    if path.is_empty() {
        let (bytes, toml) = match kind {
            ActionKind::Roles => SHIPPED_RMIX,
            ActionKind::Goals => SHIPPED_CIHRL,
        };
        let name = format!("models/{}.safetensors (built in)", section(kind));
        return from_parts(kind, Path::new(&name), bytes, toml, env, roles);
    }
    let path = Path::new(path);
    let bad = |reason: String| PolicyError::Checkpoint { path: path.to_path_buf(), reason };
    let bytes = std::fs::read(path).map_err(|e| bad(format!("cannot read: {e}")))?;
    let cfg_path = crate::nn::checkpoint_config_path(path);
    let toml = std::fs::read_to_string(&cfg_path)
        .map_err(|e| bad(format!("cannot read its config {}: {e}", cfg_path.display())))?;
    from_parts(kind, path, &bytes, &toml, env, roles)
}

/// The typed header of a Q-network checkpoint: the `[checkpoint]` table a trainer appends to
/// `NAME.toml` after the run's resolved config, holding what a loader needs to rebuild the
/// network (its feature layout and its shape) without reading the run config by key.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QCheckpointHeader {
    /// The feature layout and action count the network was trained with.
    pub spec: FeatureSpec,
    /// The agent network's shape.
    pub agent: QNetConfig,
}

/// The run-config sections an older checkpoint (before the header) is read from, typed.
#[derive(Deserialize)]
struct TrainedRun {
    policy: PolicyConfig,
    targets: TargetConfig,
    sensors: SensorConfig,
    uav: UavConfig,
    #[serde(default)]
    rmix: AgentSection,
    #[serde(default)]
    cihrl: AgentSection,
}

#[derive(Default, Deserialize)]
struct AgentSection {
    #[serde(default)]
    agent: QNetConfig,
}

/// The file `NAME.toml`: the run config plus, from this version on, the header.
#[derive(Deserialize)]
struct CheckpointFile {
    checkpoint: Option<QCheckpointHeader>,
}

impl QCheckpointHeader {
    /// The header as the `[checkpoint]` TOML tables, to append to a run config's text.
    pub fn to_toml(&self) -> String {
        #[derive(Serialize)]
        struct Wrap<'a> {
            checkpoint: &'a QCheckpointHeader,
        }
        // Plain data always serialises; an empty string would only drop the header.
        toml::to_string(&Wrap { checkpoint: self }).unwrap_or_default()
    }

    /// The header of the checkpoint config text `text` of a network of `kind`; a file without
    /// one (written before headers) gives it from its typed run config.
    pub fn read(kind: ActionKind, text: &str) -> Result<Self, String> {
        let file: CheckpointFile =
            toml::from_str(text).map_err(|e| format!("its config is not TOML: {e}"))?;
        if let Some(h) = file.checkpoint {
            if h.spec.kind != kind {
                return Err(format!("holds a {:?} network, not a {kind:?} one", h.spec.kind));
            }
            return Ok(h);
        }
        Self::from_run(kind, text)
    }

    /// The header the run config in `text` implies (what a checkpoint written before headers
    /// gives), read typed from its `[policy]`, `[targets]`, `[sensors]`, `[uav]` and agent section.
    pub fn from_run(kind: ActionKind, text: &str) -> Result<Self, String> {
        let run: TrainedRun =
            toml::from_str(text).map_err(|e| format!("its run config does not read: {e}"))?;
        let agent = match kind {
            ActionKind::Roles => run.rmix.agent,
            ActionKind::Goals => run.cihrl.agent,
        };
        let goals = run.targets.xs.len() * run.targets.ys.len();
        let spec = FeatureSpec {
            kind,
            targets: run.targets.active,
            rays: run.sensors.rays,
            goals,
            agents: agent.agent_id.then_some(run.uav.count),
            actions: match kind {
                ActionKind::Roles => Role::set(run.policy.roles).len(),
                ActionKind::Goals => goals,
            },
            messages: agent.messages,
        };
        Ok(Self { spec, agent })
    }
}

/// Builds the network the checkpoint config text `toml` describes (its [`QCheckpointHeader`])
/// and loads the `agent.` tensors of `bytes`.
pub fn from_parts(
    kind: ActionKind,
    path: &Path,
    bytes: &[u8],
    toml: &str,
    env: &EnvConfig,
    roles: usize,
) -> Result<QNet, PolicyError> {
    let bad = |reason: String| PolicyError::Checkpoint { path: path.to_path_buf(), reason };
    let QCheckpointHeader { spec: trained, agent: net_cfg } =
        QCheckpointHeader::read(kind, toml).map_err(bad)?;
    let run = run_spec(kind, env, roles, &net_cfg);
    let mismatch = [
        ("targets.active", trained.targets, run.targets),
        ("sensors.rays", trained.rays, run.rays),
        ("the goal grid size (targets.xs x targets.ys)", trained.goals, run.goals),
        ("uav.count (the network reads agent ids)", trained.agents.unwrap_or(0), run.agents.unwrap_or(0)),
        ("policy.roles", trained.actions, run.actions),
    ]
    .into_iter()
    .find(|(_, a, b)| a != b);
    if let Some((key, a, b)) = mismatch {
        let hint = if kind == ActionKind::Roles { " (or use --roles-from rules)" } else { "" };
        return Err(bad(format!(
            "was trained with {key} = {a}, this run has {b}: train a network for this setting{hint}"
        )));
    }
    let mut store = ParamStore::new(substream(0, Stream::Learn, 0));
    let net = QNet::new(&mut store, "agent", trained, &net_cfg)?;
    store.load_bytes(path, bytes, Some("agent."))?;
    Ok(net)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TOML: &str = "[policy]\nroles = 3\n[targets]\nactive = 2\nxs = [-8.0, 0.0, 8.0]\n\
                        ys = [-8.0, 0.0, 8.0]\n[sensors]\nrays = 8\n[uav]\ncount = 8\n";

    fn saved() -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rmix.safetensors");
        let env = EnvConfig::default();
        let mut store = ParamStore::new(substream(3, Stream::Learn, 0));
        QNet::new(
            &mut store,
            "agent",
            run_spec(ActionKind::Roles, &env, 3, &QNetConfig::default()),
            &QNetConfig::default(),
        )
        .unwrap();
        // A training mixer beside the agent network is ignored by the policy.
        store.linear("mixer.hyper_b_1", 4, 2).unwrap();
        store.save(&path).unwrap();
        std::fs::write(crate::nn::checkpoint_config_path(&path), TOML).unwrap();
        (dir, path)
    }

    #[test]
    fn a_header_round_trips_and_agrees_with_the_run_config_it_replaces() {
        let env = EnvConfig::default();
        let header = QCheckpointHeader {
            spec: run_spec(ActionKind::Roles, &env, 3, &QNetConfig::default()),
            agent: QNetConfig::default(),
        };
        let text = format!("{TOML}\n{}", header.to_toml());
        assert_eq!(QCheckpointHeader::read(ActionKind::Roles, &text).unwrap(), header);
        // The same facts read from the run config alone (a checkpoint written before headers).
        assert_eq!(QCheckpointHeader::read(ActionKind::Roles, TOML).unwrap(), header);
        let err = QCheckpointHeader::read(ActionKind::Goals, &text).unwrap_err();
        assert!(err.contains("Roles"), "{err}");
    }

    #[test]
    fn the_shipped_networks_carry_the_header_their_run_config_implies() {
        for (kind, (_, text)) in [(ActionKind::Roles, SHIPPED_RMIX), (ActionKind::Goals, SHIPPED_CIHRL)] {
            let file: CheckpointFile = toml::from_str(text).unwrap();
            let header = file.checkpoint.expect("a [checkpoint] header");
            assert_eq!(header, QCheckpointHeader::from_run(kind, text).unwrap(), "{kind:?}");
        }
    }

    #[test]
    fn a_checkpoint_loads_its_agent_part_for_a_fitting_run() {
        let (_dir, path) = saved();
        let net =
            load_agent_net(ActionKind::Roles, &path.display().to_string(), &EnvConfig::default(), 3).unwrap();
        assert_eq!(net.spec().actions, 3);
    }

    #[test]
    fn a_run_with_other_roles_or_rays_is_refused_by_name() {
        let (_dir, path) = saved();
        let p = path.display().to_string();
        let err = load_agent_net(ActionKind::Roles, &p, &EnvConfig::default(), 4).unwrap_err().to_string();
        assert!(
            err.contains("policy.roles = 3") && err.contains("has 4") && err.contains("--roles-from rules"),
            "{err}"
        );
        let mut env = EnvConfig::default();
        env.world.sensors.rays = 16;
        let err = load_agent_net(ActionKind::Roles, &p, &env, 3).unwrap_err().to_string();
        assert!(err.contains("sensors.rays = 8"), "{err}");
        let err = load_agent_net(ActionKind::Roles, "nowhere.safetensors", &env, 3).unwrap_err().to_string();
        assert!(err.contains("nowhere.safetensors"), "{err}");
    }
}
