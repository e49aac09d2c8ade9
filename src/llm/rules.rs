//! The `rules` backend: the rules reasoner ([`crate::reason::RulesReasoner`]) answering every
//! stage of the service with the sentences an LLM is asked for, its stage-1 role proposal by the
//! rank rule, and the rules CoNavGPT planner's one line per agent. With `llm.rules_reasoning` it
//! is the offline teacher: its chain of thought (`reason/teacher.rs`) comes before each answer and the
//! prompts an LLM would have been sent are recorded.

use crate::decision::{Role, Source, Stage};
use crate::math::{Real, Vec2};
use crate::reason::{Ask, Intent, RulesReasoner, format_point, reasoning};

use super::answer::Answer;
use super::ask::{Round, render_messages};
use super::backend::{Backend, Shared};
use super::stats::LlmStats;

impl Backend for RulesReasoner {
    fn answer(&self, shared: &Shared, round: &Round<'_>, asks: &[Ask], _: &mut LlmStats) -> Vec<Answer> {
        asks.iter()
            .map(|a| {
                let text = rules_answer(self, round, a);
                if !shared.cfg.rules_reasoning {
                    return Answer::text(text, Source::Rules);
                }
                // The offline teacher: its chain of thought first, and the prompts it answers.
                let mut answer =
                    Answer::text(format!("{}{text}", reasoning(self, round.ctx, a)), Source::Rules);
                answer.messages = render_messages(&shared.prompts, round, a).unwrap_or_default();
                answer
            })
            .collect()
    }
}

/// The answer sentence the rules reasoner (the offline teacher of `rally collect-gpt --llm
/// rules`) gives to `ask`, without its chain of thought: what a distilled student's answer is
/// compared with.
pub fn teacher_answer(r: &RulesReasoner, round: &Round<'_>, ask: &Ask) -> String {
    rules_answer(r, round, ask)
}

/// What the rules reasoner answers to `ask`: the same sentences an LLM is asked for.
fn rules_answer(r: &RulesReasoner, round: &Round<'_>, ask: &Ask) -> String {
    let Some(o) = round.ctx.observations.get(ask.agent) else { return String::new() };
    let (grid, hw) = (round.ctx.goal_points, round.ctx.half_width);
    match ask.stage {
        Stage::Init => {
            let role = proposed_role(r, round, ask.agent);
            format!("My role is {}. {}", role.name(), r.intent(o, grid, hw).text)
        }
        Stage::OneStage => r.intent(o, grid, hw).text,
        Stage::Ditto => {
            // Self-cognition without neighbours: lead when leading is a choice (DITTO's greed).
            let roles = Role::set(round.roles);
            let role = if roles.contains(&Role::Commander) { Role::Commander } else { roles[0] };
            format!("My role is {}. {}", role.name(), r.intent(o, grid, hw).text)
        }
        Stage::Cons => {
            let (goal, score) = ask.intent.unwrap_or((None, 0.0));
            let own = Intent { goal: goal.unwrap_or(o.goal), score, priority: "", text: String::new() };
            let role = ask.role.unwrap_or(Role::Executor);
            r.consensus(&own, role, &ask.neighbours, grid, round.ctx.min_formation).1
        }
        Stage::Central => central_plan(r, round),
    }
}

/// The rules backend's stage-1 role proposal for `agent`: its rank rule ([`RulesReasoner::role`])
/// over the intent scores of the agent and of its direct neighbours (`o_i.neighbours`), which the
/// deterministic reasoner can work out from their observations in the round (an LLM sees only
/// o_i); the agent nearest the seen pursuer among them may be the Decoy. With `comm.hops = 1`
/// this is the role the `rules` role source gives.
fn proposed_role(r: &RulesReasoner, round: &Round<'_>, agent: usize) -> Role {
    let obs = round.ctx.observations;
    let (grid, hw) = (round.ctx.goal_points, round.ctx.half_width);
    let o = &obs[agent];
    let score = |k: usize| r.intent(&obs[k], grid, hw).score;
    let hood: Vec<usize> = o.neighbours.iter().copied().filter(|&j| j < obs.len()).collect();
    let others: Vec<Real> = hood.iter().map(|&j| score(j)).collect();
    let closest = o.pursuer.is_some_and(|e| {
        let d = (o.position - e.position).norm();
        hood.iter().all(|&j| (obs[j].position - e.position).norm() > d)
    });
    r.role(score(agent), &others, round.roles, closest)
}

/// The rules CoNavGPT planner: active targets by urgency, each filled with the nearest agents up
/// to `max(C_min, ceil(n / K))` (at most C_max); the rest join their nearest target.
fn central_plan(r: &RulesReasoner, round: &Round<'_>) -> String {
    let obs = round.ctx.observations;
    let n = obs.len();
    let targets: Vec<(usize, Vec2)> = obs.first().map_or_else(Vec::new, |o| {
        let mut t: Vec<_> = o.targets.iter().map(|t| (t.goal, t.position, t.urgency)).collect();
        t.sort_by(|a, b| b.2.total_cmp(&a.2).then(a.0.cmp(&b.0)));
        t.into_iter().map(|(g, p, _)| (g, p)).collect()
    });
    let mut goal: Vec<Option<usize>> = vec![None; n];
    if !targets.is_empty() {
        let cap = n.div_ceil(targets.len()).max(round.ctx.min_formation).min(round.ctx.max_formation.max(1));
        let mut pairs: Vec<(Real, usize, usize)> = Vec::new();
        for (i, o) in obs.iter().enumerate() {
            for (t, (_, p)) in targets.iter().enumerate() {
                pairs.push(((p - o.position).norm(), i, t));
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        let mut load = vec![0usize; targets.len()];
        for &(_, i, t) in &pairs {
            if goal[i].is_none() && load[t] < cap {
                goal[i] = Some(targets[t].0);
                load[t] += 1;
            }
        }
        for &(_, i, t) in &pairs {
            if goal[i].is_none() {
                goal[i] = Some(targets[t].0);
            }
        }
    }
    let lines: Vec<String> = obs
        .iter()
        .enumerate()
        .map(|(i, o)| {
            let g = goal[i].unwrap_or_else(|| r.intent(o, round.ctx.goal_points, round.ctx.half_width).goal);
            format!("UAV {i}: {}", format_point(round.ctx.goal_points[g]))
        })
        .collect();
    lines.join("\n")
}
