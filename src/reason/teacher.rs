//! The offline teacher (`llm.rules_reasoning = true`, which `rally collect-gpt` sets): the
//! `rules` backend writes, before its answer sentence, the chain of thought its rules follow --
//! the threat, every active target's urgency and distance, every goal's score, the teammates in
//! reach and, in stage 2, what they proposed and how large each cluster would be --
//! and records the prompts an LLM would have been sent, so that its calls become fine-tuning
//! samples (`rally export-sft`) without a network.
//!
//! The reasoning never says "my role is" nor an answer keyword, so the answer parsers
//! (`parse.rs`, the last answer sentence wins) read exactly the sentence the plain rules backend
//! writes: the decisions are the same with and without it.

use std::fmt::Write;

use crate::decision::{DecisionContext, Stage};
use crate::env::Observation;
use crate::math::Real;

use super::{Ask, RulesReasoner, format_point};

/// The chain of thought of the rules reasoner for `ask`, ending in a newline ("" for the
/// central planner's call, which has no per-agent view).
pub fn reasoning(r: &RulesReasoner, ctx: &DecisionContext<'_>, ask: &Ask) -> String {
    let Some(o) = ctx.observations.get(ask.agent) else { return String::new() };
    let mut s = String::new();
    match ask.stage {
        Stage::Init | Stage::OneStage | Stage::Ditto => {
            me(&mut s, ctx, o);
            threat(&mut s, r, ctx, o);
            targets(&mut s, r, o);
            ranking(&mut s, r, ctx, o);
            teammates(&mut s, o, ctx);
        }
        Stage::Cons => {
            threat(&mut s, r, ctx, o);
            targets(&mut s, r, o);
            ranking(&mut s, r, ctx, o);
            heard(&mut s, ctx, ask);
            clusters(&mut s, ctx, ask);
        }
        Stage::Central => {}
    }
    s
}

fn me(s: &mut String, ctx: &DecisionContext<'_>, o: &Observation) {
    let clear = o.rays.iter().copied().fold(Real::INFINITY, Real::min);
    let _ = write!(
        s,
        "Me: UAV {} at {}, moving at {:.1} m/s, flying to {}",
        o.agent,
        format_point(o.position),
        o.velocity.norm(),
        ctx.goal_points.get(o.goal).map_or_else(|| "no point".to_string(), |&p| format_point(p))
    );
    if clear.is_finite() {
        let _ = writeln!(s, "; the nearest obstacle or wall my rays see is {clear:.1} m away.");
    } else {
        s.push_str(".\n");
    }
}

fn threat(s: &mut String, r: &RulesReasoner, ctx: &DecisionContext<'_>, o: &Observation) {
    match o.pursuer {
        Some(e) => {
            let d = (e.position - o.position).norm();
            let _ = write!(
                s,
                "Threat: the pursuer is at {}, {d:.1} m from me, moving at {:.1} m/s.",
                format_point(e.position),
                e.velocity.norm()
            );
            let near: Vec<String> =
                ctx.goal_points.iter().filter(|&&g| r.threat(o, g) > 0.0).map(|&g| format_point(g)).collect();
            if near.is_empty() {
                s.push_str(" It threatens none of the grid points.\n");
            } else {
                let _ =
                    writeln!(s, " Points it threatens or that lie on a path past it: {}.", near.join(", "));
            }
        }
        None => s.push_str("Threat: the pursuer is not in sight; every point is safe as far as I know.\n"),
    }
}

fn targets(s: &mut String, r: &RulesReasoner, o: &Observation) {
    if o.targets.is_empty() {
        s.push_str("Targets: none is active; the nearest safe point is the choice.\n");
        return;
    }
    s.push_str("Targets:");
    for t in &o.targets {
        let d = (t.position - o.position).norm();
        let safe = if r.threat(o, t.position) > 0.0 { "threatened" } else { "safe" };
        let _ = write!(s, " {} urgency {:.2}, {d:.1} m away, {safe};", format_point(t.position), t.urgency);
    }
    let best = o.targets.iter().max_by(|a, b| a.urgency.total_cmp(&b.urgency));
    if let Some(t) = best {
        let _ = writeln!(s, " the most urgent is {} ({:.2}).", format_point(t.position), t.urgency);
    }
}

fn ranking(s: &mut String, r: &RulesReasoner, ctx: &DecisionContext<'_>, o: &Observation) {
    let mut scored: Vec<(usize, Real)> =
        (0..ctx.goal_points.len()).map(|g| (g, r.score(o, g, ctx.goal_points, ctx.half_width))).collect();
    scored.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    let shown: Vec<String> =
        scored.iter().map(|&(g, v)| format!("{} {v:.2}", format_point(ctx.goal_points[g]))).collect();
    let _ = writeln!(
        s,
        "Scores (urgency, less distance and threat; I keep my current point {} unless another is clearly better): {}.",
        ctx.goal_points.get(o.goal).map_or_else(|| "none".to_string(), |&p| format_point(p)),
        shown.join("; ")
    );
}

fn teammates(s: &mut String, o: &Observation, ctx: &DecisionContext<'_>) {
    let n = o.neighbours.len();
    let near: Vec<String> = o
        .neighbours
        .iter()
        .filter_map(|&j| ctx.observations.get(j))
        .map(|m| format!("UAV {} at {:.1} m", m.agent, (m.position - o.position).norm()))
        .collect();
    let _ = writeln!(
        s,
        "Teammates: {n} within reach{}{}; a formation needs at least {} UAVs to cover a target.",
        if near.is_empty() { "" } else { ": " },
        near.join(", "),
        ctx.min_formation
    );
}

fn heard(s: &mut String, ctx: &DecisionContext<'_>, ask: &Ask) {
    let own = ask.intent.and_then(|(g, _)| g).and_then(|g| ctx.goal_points.get(g));
    let _ = write!(
        s,
        "My role: {}. My first choice: {}.",
        ask.role.map_or("Executor", |r| r.name()),
        own.map_or_else(|| "none".to_string(), |&p| format_point(p))
    );
    if ask.neighbours.is_empty() {
        s.push_str(" I heard no teammate.\n");
        return;
    }
    s.push_str(" Heard:");
    for n in &ask.neighbours {
        let point = n
            .intent
            .and_then(|g| ctx.goal_points.get(g))
            .map_or_else(|| "nothing".to_string(), |&p| format_point(p));
        let _ = write!(s, " UAV {} ({}) proposes {point}, score {:.2};", n.agent, n.role.name(), n.score);
    }
    s.push('\n');
}

fn clusters(s: &mut String, ctx: &DecisionContext<'_>, ask: &Ask) {
    let goals = ctx.goal_points.len();
    let mut count = vec![0usize; goals];
    let own = ask.intent.and_then(|(g, _)| g);
    for g in own.into_iter().chain(ask.neighbours.iter().filter_map(|n| n.intent)).filter(|&g| g < goals) {
        count[g] += 1;
    }
    let mut named: Vec<(usize, usize)> = count.iter().copied().enumerate().filter(|&(_, c)| c > 0).collect();
    named.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    let list: Vec<String> =
        named.iter().map(|&(g, c)| format!("{} {c}", format_point(ctx.goal_points[g]))).collect();
    let _ = writeln!(
        s,
        "Clusters (UAVs per point, me included): {}; a point needs at least {} to hold a formation.",
        if list.is_empty() { "none".to_string() } else { list.join(", ") },
        ctx.min_formation
    );
}
