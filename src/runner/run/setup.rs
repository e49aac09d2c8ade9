//! [`RunSetup`]: what every command builds once from its resolved [`Config`] before the first
//! episode: the environment's config, the policy factory (one LLM service, the trained networks
//! loaded and checked), the pursuer factory (its checkpoint loaded and checked) and the worker
//! threads. Anything that fails to load fails here, with the key that named it; nothing is
//! quietly replaced by a default.
//!
//! [`thread_pool`] is the one place a rayon pool is built.

use std::sync::Arc;

use anyhow::Context;

use crate::config::Config;
use crate::env::EnvConfig;
use crate::policy::{PolicyFactory, PursuerFactory};

use super::episode::{EpisodeObserver, EpisodeResult, run_episode};
use super::policies::policy_factory;

/// The worker threads of a command: `jobs` threads (0 = rayon's default: `RAYON_NUM_THREADS`,
/// else one per core), named `rally-PURPOSE-i` so a profiler shows whose they are.
pub fn thread_pool(jobs: usize, purpose: &str) -> anyhow::Result<Arc<rayon::ThreadPool>> {
    let name = format!("rally-{purpose}");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .thread_name(move |i| format!("{name}-{i}"))
        .build()
        .with_context(|| format!("cannot start the {purpose} threads"))?;
    Ok(Arc::new(pool))
}

/// The pursuer factory of `cfg` (its checkpoint loaded and checked); the error names the key.
pub(crate) fn pursuer_factory(cfg: &Config) -> anyhow::Result<PursuerFactory> {
    PursuerFactory::new(&cfg.pursuer).with_context(|| {
        let shown = if cfg.pursuer.checkpoint.is_empty() { "builtin" } else { &cfg.pursuer.checkpoint };
        format!("pursuer.checkpoint = {shown:?}")
    })
}

/// Everything the resolved config fixes for a run's episodes.
#[derive(Clone)]
pub struct RunSetup {
    env: EnvConfig,
    policies: PolicyFactory,
    pursuers: PursuerFactory,
    pool: Arc<rayon::ThreadPool>,
}

impl std::fmt::Debug for RunSetup {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunSetup")
            .field("policies", &self.policies)
            .field("pursuers", &self.pursuers)
            .field("threads", &self.pool.current_num_threads())
            .finish()
    }
}

impl RunSetup {
    /// The setup of `cfg` with `jobs` worker threads named after `purpose` (see
    /// [`thread_pool`]). Fails when the LLM backend, a trained network or the pursuer's
    /// checkpoint cannot be set up; the error names the key.
    pub fn new(cfg: &Config, jobs: usize, purpose: &str) -> anyhow::Result<Self> {
        Self::with_pool(cfg, thread_pool(jobs, purpose)?)
    }

    /// The setup of `cfg` on an existing pool (the arms of a sweep share one).
    pub fn with_pool(cfg: &Config, pool: Arc<rayon::ThreadPool>) -> anyhow::Result<Self> {
        let policies = policy_factory(cfg)?;
        let pursuers = pursuer_factory(cfg)?;
        Ok(Self { env: cfg.env(), policies, pursuers, pool })
    }

    /// The environment's config.
    pub fn env(&self) -> &EnvConfig {
        &self.env
    }

    /// The policy factory.
    pub fn policies(&self) -> &PolicyFactory {
        &self.policies
    }

    /// The pursuer factory.
    pub fn pursuers(&self) -> &PursuerFactory {
        &self.pursuers
    }

    /// The worker threads.
    pub fn pool(&self) -> &rayon::ThreadPool {
        &self.pool
    }

    /// One episode of `seed` with a fresh policy and pursuer, seen by `observer`.
    pub fn run(&self, seed: u64, observer: &mut dyn EpisodeObserver) -> EpisodeResult {
        let mut policy = self.policies.make();
        let mut pursuer = self.pursuers.make();
        run_episode(&self.env, policy.as_mut(), pursuer.as_mut(), seed, observer)
    }
}
