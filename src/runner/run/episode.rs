//! The hierarchical episode loop: pi_H every `decision_interval` steps, pi_M and pi_L every step.

use serde::{Deserialize, Serialize};

use crate::env::{
    EnvConfig, EpisodeInfo, PursuerPolicy, ReturnAccumulator, RewardTerms, StepOutcome, SwarmEnv,
};
use crate::llm::{CallTrace, LlmStats};
use crate::math::Real;
use crate::policy::{Decision, DecisionContext, HighLevelPolicy};
use crate::world::GoalId;

/// Sees an episode as it runs (recorders, progress, tests). Every method has an empty default.
pub trait EpisodeObserver {
    /// Once, after the environment is reset and before the first decision.
    fn on_start(&mut self, _env: &SwarmEnv) {}
    /// After a decision round, before the goals take effect on the next step.
    fn on_decision(&mut self, _env: &SwarmEnv, _decisions: &[Decision]) {}
    /// Right after [`EpisodeObserver::on_decision`], with the round's LLM calls (prompts, raw
    /// replies, how they read, latency, tokens); empty for policies that ask no LLM.
    fn on_llm_calls(&mut self, _env: &SwarmEnv, _calls: &[CallTrace]) {}
    /// After every step.
    fn on_step(&mut self, _env: &SwarmEnv, _outcome: &StepOutcome) {}
    /// Once, after the last step, with the episode's result.
    fn on_finish(&mut self, _env: &SwarmEnv, _result: &EpisodeResult) {}
    /// Asked before every step (and before the decision round due at it); `false` ends the
    /// episode there, unfinished: [`EpisodeObserver::on_finish`] is not called. A round already
    /// asked is always completed first, so a stop never cuts an LLM call short.
    fn keep_going(&mut self) -> bool {
        true
    }
}

/// An observer that does nothing.
impl EpisodeObserver for () {}

/// The outcome of one episode.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    /// Episode seed.
    pub seed: u64,
    /// The episode return: the weighted reward R added up as `reward.episode_return` says (by
    /// default the sum over the decision windows of each window's mean).
    pub reward: Real,
    /// Each reward component added up the same way.
    pub terms: RewardTerms,
    /// Each component times its weight (all >= 0: the return is `completion` minus the rest).
    #[serde(default)]
    pub weighted: RewardTerms,
    /// Number of UAVs.
    #[serde(default)]
    pub agents: usize,
    /// The environment's statistics.
    pub info: EpisodeInfo,
    /// Decision rounds taken.
    pub decisions: usize,
    /// How often an agent's final goal differed from its initial intent (consensus changes).
    pub goal_changes: usize,
    /// How often an agent's final goal differed from the goal it flew to before the round, from
    /// the second round on (target swaps between rounds).
    #[serde(default)]
    pub goal_switches: usize,
    /// LLM figures (all zero for policies that ask no LLM); cache hits, retries and latencies
    /// are kept but not serialised, so cached re-runs give identical results.
    pub llm: LlmStats,
}

impl EpisodeResult {
    /// The return, its components and their weighted parts from the steps `ret` has added up.
    pub(crate) fn set_return(&mut self, ret: &ReturnAccumulator, cfg: &EnvConfig) {
        (self.reward, self.terms) = ret.totals();
        self.weighted = self.terms.weighted(&cfg.reward.weights);
    }
}

/// One decision round of `policy` on `env`'s present state: what each agent observes and hears
/// (its reach over `comm.hops`), the global state in `state` (scratch) for centralised policies.
pub(crate) fn decide_round(
    env: &SwarmEnv,
    policy: &mut dyn HighLevelPolicy,
    state: &mut Vec<f32>,
) -> Vec<Decision> {
    decide_round_with(env, state, |ctx| policy.decide(ctx))
}

/// [`decide_round`] with `decide` in place of the policy's `decide` (`rally sitl` runs it on
/// another thread while the vehicles' setpoints keep streaming).
pub(crate) fn decide_round_with<R>(
    env: &SwarmEnv,
    state: &mut Vec<f32>,
    decide: impl FnOnce(&DecisionContext<'_>) -> R,
) -> R {
    let cfg = env.config();
    let observations = env.observations();
    let reach: Vec<Vec<usize>> =
        (0..env.num_agents()).map(|i| env.reachable(i, cfg.world.comm.hops)).collect();
    env.state_vector(state);
    let ctx = DecisionContext {
        step: env.step_index(),
        observations: &observations,
        reach: &reach,
        goal_points: env.goal_points(),
        max_formation: cfg.control.max_group,
        min_formation: cfg.world.targets.min_members,
        half_width: cfg.world.arena.half_width,
        state,
    };
    decide(&ctx)
}

/// After a decision round: the goals it sets (an agent taken out of the swarm keeps its own),
/// the result's counts, the observer's calls.
pub(crate) fn apply_round(
    env: &mut SwarmEnv,
    decisions: &[Decision],
    calls: &[CallTrace],
    goals: &mut Vec<GoalId>,
    result: &mut EpisodeResult,
    observer: &mut dyn EpisodeObserver,
) {
    goals.clear();
    goals.extend(env.goals().iter().enumerate().map(|(i, &g)| match decisions.get(i) {
        Some(d) if !env.is_out(i) => d.goal,
        _ => g,
    }));
    result.goal_changes += decisions.iter().filter(|d| d.goal != d.intent).count();
    if result.decisions > 0 {
        let before = env.goals();
        result.goal_switches += goals.iter().zip(before).filter(|(g, b)| g != b).count();
    }
    result.decisions += 1;
    observer.on_decision(env, decisions);
    observer.on_llm_calls(env, calls);
    env.set_goals(goals);
}

/// Runs one episode of `seed` to its step limit, or until the observer stops it (then the
/// result holds the sums so far and `on_finish` is not called).
pub fn run_episode(
    cfg: &EnvConfig,
    policy: &mut dyn HighLevelPolicy,
    pursuer: &mut dyn PursuerPolicy,
    seed: u64,
    observer: &mut dyn EpisodeObserver,
) -> EpisodeResult {
    let mut env = SwarmEnv::new(cfg.clone(), seed);
    policy.reset(seed);
    pursuer.reset(seed);
    let mut result = EpisodeResult { seed, agents: env.num_agents(), ..EpisodeResult::default() };
    observer.on_start(&env);
    let mut state = Vec::new();
    let mut goals = Vec::new();
    let mut ret = ReturnAccumulator::new(cfg.reward.episode_return, cfg.episode.decision_interval);
    while !env.done() {
        if !observer.keep_going() {
            result.set_return(&ret, cfg);
            return result;
        }
        if env.decision_due() {
            let decisions = decide_round(&env, policy, &mut state);
            apply_round(&mut env, &decisions, policy.last_calls(), &mut goals, &mut result, observer);
        }
        let out = env.step(pursuer);
        ret.push(out.reward, &out.terms);
        observer.on_step(&env, &out);
    }
    result.set_return(&ret, cfg);
    result.info = env.info().clone();
    if let Some(stats) = policy.llm_stats() {
        result.llm = stats.clone();
    }
    observer.on_finish(&env, &result);
    result
}
