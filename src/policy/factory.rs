//! [`PolicyFactory`]: builds one policy per episode from the `[policy]` and `[llm]` sections,
//! sharing a single [`LlmService`] (client, limits, cache) between all of a run's episodes.

use std::sync::Arc;

use crate::env::EnvConfig;
use crate::llm::{LlmConfig, LlmError, LlmService, TaskFacts};

use super::llm_policy::LlmPolicy;
use super::rules::RulesPolicy;
use super::{HighLevelPolicy, PolicyConfig};

/// The task constants the prompts state, from the environment's configuration.
pub fn task_facts(env: &EnvConfig) -> TaskFacts {
    TaskFacts {
        cover_radius: env.world.targets.cover_radius,
        comm_radius: env.world.comm.radius,
        enemy_radius: env.reward.enemy_radius,
    }
}

/// Makes the policies of a run.
#[derive(Clone, Debug)]
pub struct PolicyFactory {
    cfg: PolicyConfig,
    service: Option<Arc<LlmService>>,
    facts: TaskFacts,
}

impl PolicyFactory {
    /// A factory for `policy`; LLM policies get one service for `llm` (the cache is opened and
    /// the client built here, so a bad cache path fails before any episode runs).
    pub fn new(policy: &PolicyConfig, llm: &LlmConfig, env: &EnvConfig) -> Result<Self, LlmError> {
        let service =
            if policy.kind.uses_llm() { Some(Arc::new(LlmService::new(llm, &policy.rules)?)) } else { None };
        Ok(Self { cfg: policy.clone(), service, facts: task_facts(env) })
    }

    /// A factory whose LLM policies ask `service` (e.g. a `replay` service).
    pub fn with_service(policy: &PolicyConfig, service: Arc<LlmService>, env: &EnvConfig) -> Self {
        Self { cfg: policy.clone(), service: Some(service), facts: task_facts(env) }
    }

    /// The shared service, for LLM policies.
    pub fn service(&self) -> Option<&Arc<LlmService>> {
        self.service.as_ref()
    }

    /// A fresh policy for one episode.
    pub fn make(&self) -> Box<dyn HighLevelPolicy> {
        match &self.service {
            Some(s) if self.cfg.kind.uses_llm() => Box::new(LlmPolicy::new(&self.cfg, s.clone(), self.facts)),
            _ => Box::new(RulesPolicy::new(self.cfg.clone())),
        }
    }
}
