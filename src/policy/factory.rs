//! [`PolicyFactory`]: builds one policy per episode from the `[policy]` and `[llm]` sections,
//! sharing a single [`LlmService`] (client, limits, cache) between all of a run's episodes, and
//! the trained networks the policy needs (the RMIX role network for `rally` / `one-stage` with
//! `roles_from = "rmix"`, the CIHRL goal network for `cihrl`, the MAPPO networks for `mappo` and
//! `cihrl-consensus`, shipped ones by name), loaded once and checked against
//! the run's observation layout; and [`PursuerFactory`], the same for the `[pursuer]` section
//! (its PPO checkpoint read once). Neither ever stands in a default for something that fails to
//! load: a bad checkpoint is an error before any episode runs.

use std::sync::{Arc, OnceLock};

use crate::env::{EnvConfig, GreedyPursuer, IdlePursuer, PursuerPolicy};
use crate::llm::{BackendKind, LlmConfig, LlmService, TaskFacts};
use crate::world::{PursuerConfig, PursuerKind};

use super::checkpoint::{PolicyError, load_agent_net, run_scale};
use super::cihrl::CihrlPolicy;
use super::lazy::{FleePolicy, NearestGridPolicy};
use super::llm_policy::LlmPolicy;
use super::mappo::MappoPolicy;
use super::mappo_net::{MappoMethod, MappoNet, load_mappo, mappo_from_parts};
use super::model_file::model_file;
use super::pursuer::PursuerCheckpoint;
use super::qnet::{ActionKind, QNet};
use super::rmix_roles::RmixRoles;
use super::roles::RuleRoles;
use super::rules::RulesPolicy;
use super::{HighLevelPolicy, PolicyConfig, PolicyKind, RoleSource};

/// The task constants the prompts state, from the environment's configuration.
pub fn task_facts(env: &EnvConfig) -> TaskFacts {
    TaskFacts {
        cover_radius: env.world.targets.cover_radius,
        comm_radius: env.world.comm.radius,
        enemy_radius: env.reward.enemy_radius,
    }
}

/// The LLM service of `llm`; for the `local` backend, the model file `model_file` picks (its
/// re-quantised copy, or a temporary merge with `llm.local.lora` deleted once llama.cpp has it).
fn llm_service(llm: &LlmConfig, policy: &PolicyConfig) -> Result<LlmService, PolicyError> {
    if llm.backend != BackendKind::Local {
        return Ok(LlmService::new(llm, &policy.rules)?);
    }
    let file = model_file(llm)?;
    match file.path() {
        Some(path) => Ok(LlmService::with_model_file(llm, &policy.rules, path)?),
        None => Ok(LlmService::new(llm, &policy.rules)?),
    }
}

/// Makes the policies of a run.
#[derive(Clone)]
pub struct PolicyFactory {
    cfg: PolicyConfig,
    service: Option<Arc<LlmService>>,
    facts: TaskFacts,
    env: EnvConfig,
    net: Option<QNet>,
    mappo: Option<Arc<MappoNet>>,
}

impl std::fmt::Debug for PolicyFactory {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PolicyFactory")
            .field("kind", &self.cfg.kind)
            .field("net", &self.net.is_some())
            .finish()
    }
}

impl PolicyFactory {
    /// A factory for `policy`; LLM policies get one service for `llm` (the cache is opened and
    /// the client built here, so a bad cache path fails before any episode runs), and the
    /// trained network the policy needs is loaded and checked here.
    pub fn new(policy: &PolicyConfig, llm: &LlmConfig, env: &EnvConfig) -> Result<Self, PolicyError> {
        let service = if policy.kind.uses_llm() { Some(Arc::new(llm_service(llm, policy)?)) } else { None };
        Self::build(policy, service, env)
    }

    /// A factory whose LLM policies ask `service` (e.g. a `replay` service).
    pub fn with_service(
        policy: &PolicyConfig,
        service: Arc<LlmService>,
        env: &EnvConfig,
    ) -> Result<Self, PolicyError> {
        Self::build(policy, Some(service), env)
    }

    fn build(
        policy: &PolicyConfig,
        service: Option<Arc<LlmService>>,
        env: &EnvConfig,
    ) -> Result<Self, PolicyError> {
        let net = if policy.kind == PolicyKind::Cihrl {
            Some(load_agent_net(ActionKind::Goals, &policy.cihrl_checkpoint, env, policy.roles)?)
        } else if policy.kind.uses_role_seam() && policy.roles_from == RoleSource::Rmix && policy.roles > 1 {
            Some(load_agent_net(ActionKind::Roles, &policy.rmix_checkpoint, env, policy.roles)?)
        } else {
            None
        };
        let mappo = match policy.kind {
            PolicyKind::Mappo => {
                Some(Arc::new(mappo_net(MappoMethod::Mappo, &policy.mappo_checkpoint, env)?))
            }
            PolicyKind::CihrlConsensus => {
                Some(Arc::new(mappo_net(MappoMethod::CihrlConsensus, &policy.consensus_checkpoint, env)?))
            }
            _ => None,
        };
        Ok(Self { cfg: policy.clone(), service, facts: task_facts(env), env: env.clone(), net, mappo })
    }

    /// The shared service, for LLM policies.
    pub fn service(&self) -> Option<&Arc<LlmService>> {
        self.service.as_ref()
    }

    /// The trained network the policies use, if any.
    pub fn net(&self) -> Option<&QNet> {
        self.net.as_ref()
    }

    /// A fresh policy for one episode.
    pub fn make(&self) -> Box<dyn HighLevelPolicy> {
        let scale = run_scale(&self.env);
        if let Some(net) = &self.mappo {
            return Box::new(MappoPolicy::new(net.clone(), scale));
        }
        match self.cfg.kind {
            PolicyKind::NearestGrid => return Box::new(NearestGridPolicy::default()),
            PolicyKind::Flee => return Box::new(FleePolicy),
            _ => {}
        }
        match (&self.service, &self.net) {
            (_, Some(net)) if self.cfg.kind == PolicyKind::Cihrl => {
                Box::new(CihrlPolicy::new(net.clone(), scale))
            }
            (Some(s), net) if self.cfg.kind.uses_llm() => {
                let policy = LlmPolicy::new(&self.cfg, s.clone(), self.facts);
                match net {
                    Some(net) if self.cfg.kind.uses_role_seam() => {
                        let rules = RuleRoles::new(s.reasoner().clone());
                        Box::new(policy.with_roles(Box::new(RmixRoles::new(net.clone(), scale, rules))))
                    }
                    _ => Box::new(policy),
                }
            }
            _ => Box::new(RulesPolicy::new(self.cfg.clone())),
        }
    }
}

/// The shipped MAPPO networks (trained by the commands in models/README.md), built in: the two of
/// CIHRL's setting under their policies' names, and CIHRL's method trained on RALLY's setting.
const SHIPPED_MAPPO: [(&str, &[u8], &str); 3] = [
    ("mappo", include_bytes!("../../models/mappo.safetensors"), include_str!("../../models/mappo.toml")),
    (
        "cihrl-consensus",
        include_bytes!("../../models/cihrl-consensus.safetensors"),
        include_str!("../../models/cihrl-consensus.toml"),
    ),
    (
        "cihrl-consensus-rally",
        include_bytes!("../../models/cihrl-consensus-rally.safetensors"),
        include_str!("../../models/cihrl-consensus-rally.toml"),
    ),
];

/// The `method` network of `path` for a run with `env`: "" = the shipped one of the method's
/// name, "builtin:NAME" = the shipped `models/NAME.safetensors`, else a file.
fn mappo_net(method: MappoMethod, path: &str, env: &EnvConfig) -> Result<MappoNet, PolicyError> {
    let name = match path.strip_prefix("builtin:") {
        Some(name) => name,
        None if path.is_empty() => method.name(),
        None => return load_mappo(method, std::path::Path::new(path), env),
    };
    let file = std::path::PathBuf::from(format!("models/{name}.safetensors (built in)"));
    let Some((_, bytes, toml)) = SHIPPED_MAPPO.iter().find(|(n, _, _)| *n == name) else {
        let known: Vec<&str> = SHIPPED_MAPPO.iter().map(|(n, _, _)| *n).collect();
        let reason = format!("no such built-in network (built in: {})", known.join(", "));
        return Err(PolicyError::Checkpoint { path: file, reason });
    };
    mappo_from_parts(method, &file, bytes, toml, env)
}

/// Makes the pursuers of a run from the `[pursuer]` section: `ppo` plays `pursuer.checkpoint`
/// (`""` or `"builtin"`: the shipped one), read once here; `greedy` and `none` need nothing.
#[derive(Clone, Debug)]
pub struct PursuerFactory {
    kind: PursuerKind,
    checkpoint: Option<PursuerCheckpoint>,
}

impl PursuerFactory {
    /// A factory for `cfg`; fails when the PPO checkpoint cannot be read or does not fit.
    pub fn new(cfg: &PursuerConfig) -> Result<Self, PolicyError> {
        let checkpoint = match cfg.kind {
            PursuerKind::Ppo if cfg.checkpoint.is_empty() || cfg.checkpoint == "builtin" => {
                Some(builtin_pursuer()?.clone())
            }
            PursuerKind::Ppo => Some(PursuerCheckpoint::load(&cfg.checkpoint)?),
            PursuerKind::Greedy | PursuerKind::None => None,
        };
        Ok(Self { kind: cfg.kind, checkpoint })
    }

    /// A fresh pursuer for one episode.
    pub fn make(&self) -> Box<dyn PursuerPolicy> {
        match (&self.checkpoint, self.kind) {
            (Some(c), _) => Box::new(c.pursuer()),
            (None, PursuerKind::None) => Box::new(IdlePursuer),
            (None, _) => Box::new(GreedyPursuer::new()),
        }
    }
}

/// The embedded checkpoint, loaded once per process (a test checks that it loads).
fn builtin_pursuer() -> Result<&'static PursuerCheckpoint, PolicyError> {
    static BUILTIN: OnceLock<Result<PursuerCheckpoint, String>> = OnceLock::new();
    BUILTIN.get_or_init(|| PursuerCheckpoint::load("builtin").map_err(|e| e.to_string())).as_ref().map_err(
        |reason| PolicyError::Checkpoint {
            path: "builtin:models/pursuer.safetensors".into(),
            reason: reason.clone(),
        },
    )
}
