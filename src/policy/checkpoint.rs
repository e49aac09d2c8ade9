//! Loading a trained agent network for a policy: the RMIX role network and the CIHRL goal
//! network, from a checkpoint (`NAME.safetensors` + the training run's resolved config in
//! `NAME.toml`) or from the shipped `models/rmix.*` / `models/cihrl.*` embedded in the binary,
//! so `rally eval` works from any directory.
//!
//! The checkpoint's config fixes the network's shape and feature layout; a run whose
//! observation differs (another number of active targets, rays, grid points, roles) is refused
//! with an error naming the key, rather than fed features the network never saw.

use std::path::{Path, PathBuf};

use crate::env::{EnvConfig, Role};
use crate::llm::LlmError;
use crate::nn::{NnError, ParamStore};
use crate::rng::{Stream, substream};

use super::qnet::{ActionKind, FeatureScale, FeatureSpec, QNet, QNetConfig};

/// The shipped RMIX role network (trained by the README's `rally train-rmix` command).
pub const SHIPPED_RMIX: (&[u8], &str) =
    (include_bytes!("../../models/rmix.safetensors"), include_str!("../../models/rmix.toml"));

/// The shipped CIHRL goal network (trained by the README's `rally train-cihrl` command).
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
            NnError::Checkpoint { path, reason } => PolicyError::Checkpoint { path, reason },
            other => PolicyError::Checkpoint { path: PathBuf::new(), reason: other.to_string() },
        }
    }
}

/// The feature layout a run with `env` and `roles` roles gives the network of `kind`.
pub fn run_spec(kind: ActionKind, env: &EnvConfig, roles: usize, agent_id: bool) -> FeatureSpec {
    let t = &env.world.targets;
    let goals = t.xs.len() * t.ys.len();
    FeatureSpec {
        kind,
        targets: t.active,
        rays: env.world.sensors.rays,
        goals,
        agents: agent_id.then_some(env.world.uav.count),
        actions: match kind {
            ActionKind::Roles => Role::set(roles).len(),
            ActionKind::Goals => goals,
        },
    }
}

/// The observation scales of `env`.
pub fn run_scale(env: &EnvConfig) -> FeatureScale {
    FeatureScale {
        half_width: env.world.arena.half_width,
        obs_radius: env.world.sensors.obs_radius,
        ray_range: env.world.sensors.ray_range,
    }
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

/// Builds the network the config text `toml` describes and loads the `agent.` tensors of `bytes`.
pub fn from_parts(
    kind: ActionKind,
    path: &Path,
    bytes: &[u8],
    toml: &str,
    env: &EnvConfig,
    roles: usize,
) -> Result<QNet, PolicyError> {
    let bad = |reason: String| PolicyError::Checkpoint { path: path.to_path_buf(), reason };
    let cfg: toml::Value = toml::from_str(toml).map_err(|e| bad(format!("its config is not TOML: {e}")))?;
    let get = |key: &str| key.split('.').try_fold(&cfg, |v, k| v.get(k));
    let int = |key: &str| -> Result<usize, PolicyError> {
        get(key)
            .and_then(toml::Value::as_integer)
            .map(|v| v.max(0) as usize)
            .ok_or_else(|| bad(format!("its config has no `{key}`")))
    };
    let len = |key: &str| -> Result<usize, PolicyError> {
        get(key)
            .and_then(toml::Value::as_array)
            .map(Vec::len)
            .ok_or_else(|| bad(format!("its config has no `{key}`")))
    };
    let net_cfg: QNetConfig = match get(&format!("{}.agent", section(kind))) {
        Some(v) => v.clone().try_into().map_err(|e| bad(format!("bad `{}.agent`: {e}", section(kind))))?,
        None => QNetConfig::default(),
    };
    let trained_roles = int("policy.roles")?;
    let goals = len("targets.xs")? * len("targets.ys")?;
    let trained = FeatureSpec {
        kind,
        targets: int("targets.active")?,
        rays: int("sensors.rays")?,
        goals,
        agents: if net_cfg.agent_id { Some(int("uav.count")?) } else { None },
        actions: match kind {
            ActionKind::Roles => Role::set(trained_roles).len(),
            ActionKind::Goals => goals,
        },
    };
    let run = run_spec(kind, env, roles, net_cfg.agent_id);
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
        QNet::new(&mut store, "agent", run_spec(ActionKind::Roles, &env, 3, false), &QNetConfig::default())
            .unwrap();
        // A training mixer beside the agent network is ignored by the policy.
        store.linear("mixer.hyper_b_1", 4, 2).unwrap();
        store.save(&path).unwrap();
        std::fs::write(crate::nn::checkpoint_config_path(&path), TOML).unwrap();
        (dir, path)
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
