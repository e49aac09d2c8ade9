//! [`LlmPolicy`]: the LLM policies behind one decision loop.
//!
//! - `rally`: stage 1 asks every agent at once (LLM_init on o_i) and reads g'_i and the proposed
//!   role k_GPT; the role source gives k_i (`llm`: the proposal; `rmix`: the role network on
//!   (o_i, g'_i), overriding it; `rules`: the rank rule); agents exchange (p, v, g', k) with the agents in reach; stage 2 asks every agent
//!   at once (LLM_cons on z_i) and reads g_i; an unusable answer takes the role fallback.
//! - `one-stage`: roles first (from the rules intent, the seam's input), then one call per agent
//!   with its role, no refinement.
//! - `ditto`: one call per agent that names its own role and goal.
//! - `conavgpt`: one centralised call with the global state names every agent's goal.
//!
//! An unusable stage-1 answer makes the goal an agent flies to its initial intent; an unusable
//! single-call answer keeps that goal. Each is counted in [`LlmStats`], per stage and per role.

use std::sync::Arc;
use std::time::Instant;

use crate::decision::{Fallback, Role, Source, Stage, Verdict};
use crate::llm::{
    Answer, Ask, BackendKind, CallTrace, LlmService, LlmStats, Reading, Round, TaskFacts, read_answer,
    read_assignments, read_role, teacher_answer,
};
use crate::math::Real;
use crate::reason::NeighbourView;
use crate::world::GoalId;

use super::roles::{RandomRoles, RoleSelector, RuleRoles, role_fallback};
use super::{Decision, DecisionContext, HighLevelPolicy, PolicyConfig, PolicyKind, RoleSource};

/// An LLM policy (`rally`, `one-stage`, `ditto` or `conavgpt`).
pub struct LlmPolicy {
    kind: PolicyKind,
    roles: usize,
    source: RoleSource,
    service: Arc<LlmService>,
    selector: Box<dyn RoleSelector>,
    rules_roles: RuleRoles,
    facts: TaskFacts,
    seed: u64,
    stats: LlmStats,
    trace: Vec<CallTrace>,
}

impl LlmPolicy {
    /// A policy of `cfg.kind` asking `service`, with the rules role rule in the role seam.
    pub fn new(cfg: &PolicyConfig, service: Arc<LlmService>, facts: TaskFacts) -> Self {
        let rules_roles = RuleRoles::new(service.reasoner().clone());
        let selector: Box<dyn RoleSelector> = match cfg.roles_from {
            RoleSource::Random => Box::new(RandomRoles::default()),
            _ => Box::new(rules_roles.clone()),
        };
        Self {
            kind: cfg.kind,
            roles: cfg.roles,
            source: cfg.roles_from,
            selector,
            rules_roles,
            service,
            facts,
            seed: 0,
            stats: LlmStats::default(),
            trace: Vec::new(),
        }
    }

    /// Replaces the role seam (the RMIX network plugs in here).
    pub fn with_roles(mut self, selector: Box<dyn RoleSelector>) -> Self {
        self.selector = selector;
        self
    }

    /// The round the backends see: `ctx` itself, borrowed, with the episode seed, the roles in
    /// play and the task's constants.
    fn round<'a>(&self, ctx: &'a DecisionContext<'a>) -> Round<'a> {
        Round { seed: self.seed, ctx, roles: self.roles, facts: self.facts }
    }

    /// Asks, counts tokens, and keeps a trace of every call.
    fn ask(&mut self, round: &Round<'_>, asks: &[Ask]) -> Vec<Answer> {
        let answers = self.service.answer_all(round, asks, &mut self.stats);
        for a in &answers {
            self.stats.prompt_tokens += a.prompt_tokens as u64;
            self.stats.completion_tokens += a.completion_tokens as u64;
        }
        answers
    }

    /// Counts `reading` of `answer` for `stage` and traces the call.
    fn judge(&mut self, ask: &Ask, answer: &Answer, legal: bool) -> Verdict {
        let verdict = match (&answer.text, legal) {
            (None, _) => Verdict::Failed,
            (Some(_), true) => Verdict::Parsed,
            (Some(_), false) => Verdict::Illegal,
        };
        self.stats.count(ask.stage, verdict);
        self.trace.push(CallTrace {
            stage: ask.stage,
            agent: ask.agent,
            messages: answer.messages.clone(),
            reply: answer.text.clone(),
            error: answer.error.as_ref().map(ToString::to_string),
            verdict,
            source: answer.source,
            latency_ms: answer.latency_ms,
            prompt_tokens: answer.prompt_tokens,
            completion_tokens: answer.completion_tokens,
            attempts: answer.attempts,
        });
        verdict
    }

    /// Compares the goal of a model's RALLY answer (`None` when it named none) with the goal of
    /// the rules teacher's answer to the same call, read by the same rule (`read_answer`), and counts it
    /// (`llm.json`'s per-stage `compared` / `agree`): the distilled student's agreement with its
    /// teacher on the student's own states. Nothing is compared when the rules answer anyway.
    fn compare(&mut self, round: &Round<'_>, ask: &Ask, goal: Option<GoalId>) {
        if self.service.backend() == BackendKind::Rules {
            return;
        }
        let text = teacher_answer(self.service.reasoner(), round, ask);
        let teacher = read_answer(ask.stage, &text, round.ctx.goal_points, self.tolerance()).goal();
        self.stats.compare(ask.stage, goal.is_some() && goal == teacher);
    }

    /// The round's roles from the configured source: the LLM's stage-1 proposals (an answer
    /// without a role of the set takes the rules role rule's, counted in `role_fallbacks`), or the
    /// role seam (RMIX or the rules rank rule), which overrides them.
    fn roles_of(
        &mut self,
        ctx: &DecisionContext<'_>,
        intents: &[GoalId],
        scores: &[Real],
        proposals: &[Option<Role>],
    ) -> Vec<Role> {
        if self.source != RoleSource::Llm {
            return self.selector.roles(ctx, intents, scores, self.roles);
        }
        if proposals.iter().all(Option::is_some) {
            return proposals.iter().map(|r| r.unwrap_or(Role::Executor)).collect();
        }
        let rules = self.rules_roles.roles(ctx, intents, scores, self.roles);
        proposals
            .iter()
            .zip(rules)
            .map(|(p, r)| {
                p.unwrap_or_else(|| {
                    self.stats.role_fallbacks += 1;
                    r
                })
            })
            .collect()
    }

    fn tolerance(&self) -> f64 {
        self.service.config().goal_tolerance
    }

    fn rally(&mut self, ctx: &DecisionContext<'_>) -> Vec<Decision> {
        let round = self.round(ctx);
        let n = ctx.observations.len();
        let asks: Vec<Ask> = (0..n).map(|i| Ask::new(Stage::Init, i)).collect();
        let first = self.ask(&round, &asks);
        let mut valid: Vec<Option<GoalId>> = Vec::with_capacity(n);
        for (ask, a) in asks.iter().zip(&first) {
            self.judge(ask, a, a.reading.goal().is_some());
            self.compare(&round, ask, a.reading.goal());
            valid.push(a.reading.goal());
        }
        let intents: Vec<GoalId> = (0..n)
            .map(|i| {
                valid[i].unwrap_or_else(|| {
                    self.stats.intent_fallbacks += 1;
                    ctx.observations[i].goal
                })
            })
            .collect();
        let set = Role::set(self.roles);
        let proposals: Vec<Option<Role>> =
            first.iter().map(|a| a.text.as_deref().and_then(|t| read_role(t, set))).collect();
        // The rules score of every intent, once: the role rule ranks by it and z_i carries it.
        let scores = self.rules_roles.scores(ctx, &intents);
        let roles = self.roles_of(ctx, &intents, &scores, &proposals);
        let hoods: Vec<Vec<NeighbourView>> = (0..n)
            .map(|i| {
                ctx.reach[i]
                    .iter()
                    .map(|&j| NeighbourView {
                        agent: j,
                        position: ctx.observations[j].position,
                        velocity: ctx.observations[j].velocity,
                        intent: valid[j],
                        role: roles[j],
                        score: scores[j],
                    })
                    .collect()
            })
            .collect();
        let asks: Vec<Ask> = (0..n)
            .map(|i| Ask {
                stage: Stage::Cons,
                agent: i,
                role: Some(roles[i]),
                intent: Some((valid[i], scores[i])),
                neighbours: hoods[i].clone(),
            })
            .collect();
        let second = self.ask(&round, &asks);
        (0..n)
            .map(|i| {
                let a = &second[i];
                self.judge(&asks[i], a, a.reading.goal().is_some());
                self.compare(&round, &asks[i], a.reading.goal());
                let (goal, fallback) = match a.reading.goal() {
                    Some(g) => (g, None),
                    None => {
                        self.stats.fallbacks.add(roles[i]);
                        let (g, f) =
                            role_fallback(roles[i], intents[i], ctx.observations[i].position, &hoods[i]);
                        (g, Some(f))
                    }
                };
                Decision {
                    goal,
                    role: roles[i],
                    proposed_role: proposals[i],
                    intent: intents[i],
                    initial_text: first[i].text.clone().unwrap_or_default(),
                    consensus_text: a.text.clone().unwrap_or_default(),
                    fallback,
                }
            })
            .collect()
    }

    /// One call per agent (`one-stage`, `ditto`); the goal kept on an unusable answer is the
    /// one the agent flies to.
    fn single(&mut self, ctx: &DecisionContext<'_>, stage: Stage) -> Vec<Decision> {
        let round = self.round(ctx);
        let n = ctx.observations.len();
        let grid = ctx.goal_points;
        let roles: Vec<Option<Role>> = if stage == Stage::OneStage {
            let reasoner = self.service.reasoner();
            let proxy: Vec<_> =
                ctx.observations.iter().map(|o| reasoner.intent(o, grid, ctx.half_width)).collect();
            let goals: Vec<GoalId> = proxy.iter().map(|t| t.goal).collect();
            let scores: Vec<Real> = proxy.iter().map(|t| t.score).collect();
            self.selector.roles(ctx, &goals, &scores, self.roles).into_iter().map(Some).collect()
        } else {
            vec![None; n]
        };
        let asks: Vec<Ask> = (0..n).map(|i| Ask { role: roles[i], ..Ask::new(stage, i) }).collect();
        let answers = self.ask(&round, &asks);
        (0..n)
            .map(|i| {
                let a = &answers[i];
                let text = a.text.as_deref();
                // DITTO's own role is its proposal and the role it takes.
                let proposed = if roles[i].is_none() {
                    text.and_then(|t| read_role(t, Role::set(self.roles)))
                } else {
                    None
                };
                let role = roles[i].or(proposed).unwrap_or_else(|| {
                    self.stats.role_fallbacks += 1;
                    Role::Executor
                });
                self.judge(&asks[i], a, a.reading.goal().is_some());
                let (goal, fallback) = match a.reading.goal() {
                    Some(g) => (g, None),
                    None => {
                        self.stats.fallbacks.add(role);
                        (ctx.observations[i].goal, Some(Fallback::OwnIntent))
                    }
                };
                Decision {
                    goal,
                    role,
                    proposed_role: proposed,
                    intent: goal,
                    initial_text: a.text.clone().unwrap_or_default(),
                    consensus_text: String::new(),
                    fallback,
                }
            })
            .collect()
    }

    /// One centralised call; agents without a legal point keep the goal they fly to.
    fn central(&mut self, ctx: &DecisionContext<'_>) -> Vec<Decision> {
        let round = self.round(ctx);
        let n = ctx.observations.len();
        let ask = Ask::new(Stage::Central, 0);
        let answer = self.ask(&round, std::slice::from_ref(&ask)).pop();
        let answer = answer.unwrap_or_else(unreachable_answer);
        let points = answer.text.as_deref().map_or_else(|| vec![None; n], |t| read_assignments(t, n));
        let goals: Vec<Option<GoalId>> =
            points.iter().map(|&p| Reading::of(p, ctx.goal_points, self.tolerance()).goal()).collect();
        self.judge(&ask, &answer, goals.iter().all(Option::is_some));
        (0..n)
            .map(|i| {
                let (goal, fallback) = match goals[i] {
                    Some(g) => (g, None),
                    None => {
                        self.stats.fallbacks.add(Role::Executor);
                        (ctx.observations[i].goal, Some(Fallback::OwnIntent))
                    }
                };
                Decision {
                    goal,
                    role: Role::Executor,
                    proposed_role: None,
                    intent: goal,
                    initial_text: answer.text.clone().unwrap_or_default(),
                    consensus_text: String::new(),
                    fallback,
                }
            })
            .collect()
    }
}

/// The answer of a call that `answer_all` did not return (it always returns one per ask).
fn unreachable_answer() -> Answer {
    Answer::failed(crate::llm::CallError::NotRecorded, Source::Rules)
}

impl HighLevelPolicy for LlmPolicy {
    fn name(&self) -> &str {
        self.kind.name()
    }

    fn reset(&mut self, seed: u64) {
        self.seed = seed;
        self.selector.reset(seed);
        self.stats = LlmStats::default();
        self.trace.clear();
    }

    fn decide(&mut self, ctx: &DecisionContext<'_>) -> Vec<Decision> {
        let start = Instant::now();
        self.trace.clear();
        let decisions = match self.kind {
            PolicyKind::OneStage => self.single(ctx, Stage::OneStage),
            PolicyKind::Ditto => self.single(ctx, Stage::Ditto),
            PolicyKind::Conavgpt => self.central(ctx),
            PolicyKind::Rally
            | PolicyKind::Rules
            | PolicyKind::Cihrl
            | PolicyKind::Mappo
            | PolicyKind::CihrlConsensus
            | PolicyKind::NearestGrid
            | PolicyKind::Flee => self.rally(ctx),
        };
        self.stats.rounds_ms.push(start.elapsed().as_secs_f64() * 1e3);
        decisions
    }

    fn llm_stats(&self) -> Option<&LlmStats> {
        Some(&self.stats)
    }

    fn last_calls(&self) -> &[CallTrace] {
        &self.trace
    }
}
