//! Decision-step transitions for the value-decomposition trainer, from running episodes and from
//! recorded ones.
//!
//! [`TransitionCollector`] is an [`EpisodeObserver`]: at every decision round it encodes each
//! agent's features (the same the policy saw: o_i and g'_i, or for CIHRL its goal and its
//! neighbours' goals), its action (role or goal) and the global state s; its reward is the round's
//! share of the episode return (the mean step reward until the next round under `window-mean`,
//! their sum under `step-sum`), and the next round closes the transition with s' (the episode's
//! end closes the last one with done).
//!
//! [`offline_transitions`] turns an episode log (`eval --record`, `collect-gpt`) into transitions
//! by re-simulating it: the log holds the seed, the resolved config and every agent's role,
//! intent and goal per round, and the simulator is deterministic, so replaying the recorded
//! decisions gives back the exact observations (the recorded reward is checked against the
//! re-simulated one).

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

use crate::config::Config;
use crate::decision::Role;
use crate::env::{EpisodeReturn, StepOutcome, SwarmEnv};
use crate::learn::Transition;
use crate::policy::{
    ActionKind, Decision, DecisionContext, FeatureScale, FeatureSpec, HighLevelPolicy, PursuerFactory,
};
use crate::record::EpisodeLog;

use crate::runner::run::episode::{EpisodeObserver, EpisodeResult, run_episode};

/// Collects the transitions of one episode.
#[derive(Clone, Debug)]
pub struct TransitionCollector {
    spec: FeatureSpec,
    scale: FeatureScale,
    roles: usize,
    hops: usize,
    reward_scale: f64,
    pending: Option<(Transition, bool)>,
    reward: f64,
    steps: usize,
    window_mean: bool,
    /// The finished transitions, in order.
    pub transitions: Vec<Transition>,
    /// Rounds whose action could not be stored (a role outside the role set).
    pub skipped: usize,
}

impl TransitionCollector {
    /// A collector for features `spec` with `roles` roles, messages over `hops` hops, rewards
    /// multiplied by `reward_scale`.
    pub fn new(spec: FeatureSpec, scale: FeatureScale, roles: usize, hops: usize, reward_scale: f64) -> Self {
        Self {
            spec,
            scale,
            roles,
            hops,
            reward_scale,
            pending: None,
            reward: 0.0,
            steps: 0,
            window_mean: true,
            transitions: Vec::new(),
            skipped: 0,
        }
    }

    fn close(&mut self, next: Option<(&[f32], &[f32])>) {
        if let Some((mut t, valid)) = self.pending.take() {
            // The round's share of the episode return: its mean step under `window-mean`.
            let r = if self.window_mean { self.reward / self.steps.max(1) as f64 } else { self.reward };
            t.reward = (r * self.reward_scale) as f32;
            t.done = next.is_none();
            if let Some((s, f)) = next {
                t.next_state = s.to_vec();
                t.next_features = f.to_vec();
            }
            if valid {
                self.transitions.push(t);
            } else {
                self.skipped += 1;
            }
        }
        self.reward = 0.0;
        self.steps = 0;
    }
}

impl EpisodeObserver for TransitionCollector {
    fn on_decision(&mut self, env: &SwarmEnv, decisions: &[Decision]) {
        let obs = env.observations();
        let mut state = Vec::new();
        env.state_vector(&mut state);
        let mut features = Vec::with_capacity(obs.len() * self.spec.dim());
        let mut actions = Vec::with_capacity(obs.len());
        let mut valid = decisions.len() == obs.len();
        let set = Role::set(self.roles);
        for (i, (o, d)) in obs.iter().zip(decisions).enumerate() {
            match self.spec.kind {
                ActionKind::Roles => {
                    let heard: Vec<usize> =
                        env.reachable(i, self.hops).iter().map(|&j| decisions[j].intent).collect();
                    self.spec.encode(o, &self.scale, d.intent, &heard, &mut features);
                    let a = set.iter().position(|&r| r == d.role);
                    valid &= a.is_some();
                    actions.push(a.unwrap_or(0) as u32);
                }
                ActionKind::Goals => {
                    let heard: Vec<usize> =
                        env.reachable(i, self.hops).iter().map(|&j| obs[j].goal).collect();
                    self.spec.encode(o, &self.scale, o.goal, &heard, &mut features);
                    actions.push(d.goal as u32);
                }
            }
        }
        self.close(Some((&state, &features)));
        let t = Transition { state, features, actions, ..Transition::default() };
        self.pending = Some((t, valid));
    }

    fn on_step(&mut self, env: &SwarmEnv, outcome: &StepOutcome) {
        self.window_mean = env.config().reward.episode_return == EpisodeReturn::WindowMean;
        self.reward += outcome.reward;
        self.steps += 1;
    }

    fn on_finish(&mut self, _env: &SwarmEnv, _result: &EpisodeResult) {
        self.close(None);
    }
}

/// Plays back recorded decision rounds.
struct Scripted {
    rounds: Vec<Vec<Decision>>,
    next: usize,
}

impl HighLevelPolicy for Scripted {
    fn name(&self) -> &str {
        "recorded"
    }

    fn decide(&mut self, ctx: &DecisionContext<'_>) -> Vec<Decision> {
        let round = self.rounds.get(self.next).cloned();
        self.next += 1;
        round.unwrap_or_else(|| {
            let keep = |o: &crate::env::Observation| Decision {
                goal: o.goal,
                role: Role::Executor,
                proposed_role: None,
                intent: o.goal,
                initial_text: String::new(),
                consensus_text: String::new(),
                fallback: None,
            };
            ctx.observations.iter().map(keep).collect()
        })
    }
}

/// The `.mcap` files `paths` name: files as given, directories by their `.mcap` files, sorted.
pub fn expand_logs(paths: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for p in paths {
        if p.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(p)
                .with_context(|| format!("cannot read {}", p.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|x| x == "mcap"))
                .collect();
            found.sort();
            if found.is_empty() {
                bail!("no episode logs (.mcap) in {}", p.display());
            }
            files.extend(found);
        } else {
            files.push(p.clone());
        }
    }
    Ok(files)
}

/// The transitions of the episode logged at `path`, for a trainer of `kind` set up by `train`
/// (the log's swarm size and observation layout must match it).
pub fn offline_transitions(path: &Path, train: &Config, kind: ActionKind) -> anyhow::Result<Vec<Transition>> {
    let log =
        EpisodeLog::read(path).with_context(|| format!("cannot read the episode log {}", path.display()))?;
    let cfg: Config = serde_json::from_value(log.start.config.clone())
        .with_context(|| format!("{}: its config is not one this rally reads", path.display()))?;
    let agent = match kind {
        ActionKind::Roles => &train.rmix.agent,
        ActionKind::Goals => &train.cihrl.agent,
    };
    let (env, want) = (cfg.env(), train.env());
    let spec = crate::policy::run_spec(kind, &want, train.policy.roles, agent);
    let theirs = crate::policy::run_spec(kind, &env, train.policy.roles, agent);
    if cfg.uav.count != train.uav.count || spec != theirs || cfg.targets.active != train.targets.active {
        bail!(
            "{}: recorded with {} UAVs, {} active targets, {} rays and {} grid points; training uses {}, {}, {}, {}",
            path.display(),
            cfg.uav.count,
            theirs.targets,
            theirs.rays,
            theirs.goals,
            train.uav.count,
            spec.targets,
            spec.rays,
            spec.goals
        );
    }
    let n = cfg.uav.count;
    let mut rounds: Vec<Vec<Decision>> = Vec::new();
    for d in &log.decisions {
        while rounds.len() <= d.round {
            rounds.push(Vec::with_capacity(n));
        }
        rounds[d.round].push(Decision {
            goal: d.goal,
            role: d.role,
            proposed_role: None,
            intent: d.intent,
            initial_text: String::new(),
            consensus_text: String::new(),
            fallback: None,
        });
    }
    if rounds.iter().any(|r| r.len() != n) {
        bail!("{}: a decision round does not hold one decision per agent", path.display());
    }
    let scale = crate::policy::run_scale(&env);
    let tcfg = if kind == ActionKind::Roles { &train.rmix } else { &train.cihrl };
    let mut collector =
        TransitionCollector::new(spec, scale, train.policy.roles, cfg.comm.hops, tcfg.reward_scale);
    let mut policy = Scripted { rounds, next: 0 };
    // The log's own pursuer: another checkpoint would not replay the logged episode.
    let mut pursuer = PursuerFactory::new(&cfg.pursuer)
        .with_context(|| format!("{}: its pursuer.checkpoint", path.display()))?
        .make();
    let result = run_episode(&env, &mut policy, pursuer.as_mut(), log.start.seed, &mut collector);
    if let Some(end) = &log.end {
        let tol = 1e-6 * end.reward.abs().max(1.0);
        if (result.reward - end.reward).abs() > tol {
            bail!(
                "{}: replaying its decisions gives reward {:.3}, the log says {:.3} (recorded by another version?)",
                path.display(),
                result.reward,
                end.reward
            );
        }
    }
    Ok(collector.transitions)
}
