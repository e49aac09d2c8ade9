//! What one LLM call is about ([`Ask`]: stage, agent, role, intent, neighbours) within a decision
//! round ([`Round`]: o_i of every agent, G, the task's constants), and how it becomes chat
//! messages: the static system part (X_task, M_CoT) first, then the per-call user part filled
//! from o_i or z_i. Also the answer shapes for constrained decoding (GBNF and regex).

use crate::check::config_section;
use serde::Serialize;

use crate::decision::{DecisionContext, Role, Stage};
use crate::env::Observation;
use crate::math::{Real, Vec2, vec2};

use super::error::LlmError;
use super::prompt::{PromptSet, STATIC_VARS, Vars};
use crate::reason::{Ask, format_point};

/// The user-part template of `stage` (`prompts/NAME.md`).
fn template(stage: Stage) -> &'static str {
    match stage {
        Stage::Init => "y_init",
        Stage::Cons => "y_cons",
        Stage::OneStage => "one_stage",
        Stage::Ditto => "ditto",
        Stage::Central => "conavgpt",
    }
}

config_section! {
    /// Task constants the prompts state that a decision context does not carry.
    #[derive(Clone, Copy, Debug, PartialEq)]
    pub struct TaskFacts {
        /// A formation covers a target within this distance, in m.
        pub cover_radius: Real = 3.0,
        /// Communication radius, in m.
        pub comm_radius: Real = 3.0,
        /// The pursuer's reach (the enemy term's radius), in m.
        pub enemy_radius: Real = 2.0,
    }
}

/// One decision round, as the backends see it.
#[derive(Clone, Copy, Debug)]
pub struct Round<'a> {
    /// Episode seed.
    pub seed: u64,
    /// The decision round: its step, o_i of every agent, G, the arena, C_min / C_max and s.
    pub ctx: &'a DecisionContext<'a>,
    /// Number of roles in play (1-4).
    pub roles: usize,
    /// Task constants.
    pub facts: TaskFacts,
}

/// One chat message.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize)]
pub struct ChatMessage {
    /// `system`, `user` or (a few-shot example's answer) `assistant`.
    pub role: &'static str,
    /// The text.
    pub content: String,
    /// Bytes at the start of `content`, ending at a line break, that are the same for every
    /// agent of a run (of a role, in stage 2): the text before the template's first per-agent
    /// placeholder. The local backend computes the KV cache of a prompt up to there once.
    /// Never sent.
    #[serde(skip)]
    pub fixed: usize,
}

impl ChatMessage {
    /// A message with no fixed part.
    pub fn new(role: &'static str, content: impl Into<String>) -> Self {
        Self { role, content: content.into(), fixed: 0 }
    }
}

/// Placeholders whose values are the same for every agent of a run, or of a role: the part of
/// a question before any other placeholder is cached by the local backend.
const FIXED_VARS: &[&str] = &["role_list", "role", "role_strategy"];

/// A few-shot example is shown only when its answer names a grid point this closely, in m.
const FEW_SHOT_TOLERANCE: Real = 1e-3;

fn num(x: Real) -> String {
    let r = (x * 10.0).round() / 10.0;
    if r.fract() == 0.0 { format!("{}", r as i64) } else { format!("{r:.1}") }
}

/// The values of [`super::prompt::STATIC_VARS`] for a round.
fn static_vars(r: &Round<'_>) -> Vars {
    let points: Vec<String> = r.ctx.goal_points.iter().map(|&p| format_point(p)).collect();
    Vars::from([
        ("num_agents", r.ctx.observations.len().to_string()),
        ("arena_width", num(2.0 * r.ctx.half_width)),
        ("min_formation", r.ctx.min_formation.to_string()),
        ("max_formation", r.ctx.max_formation.to_string()),
        ("cover_radius", num(r.facts.cover_radius)),
        ("comm_radius", num(r.facts.comm_radius)),
        ("enemy_radius", num(r.facts.enemy_radius)),
        ("goal_points", points.join(", ")),
    ])
}

/// Adds o_i's values.
fn agent_vars(vars: &mut Vars, r: &Round<'_>, o: &Observation) {
    let goal =
        r.ctx.goal_points.get(o.goal).map_or_else(|| "no target yet".to_string(), |&p| format_point(p));
    let pursuer = match o.pursuer {
        Some(e) => format!(
            "seen at {}, moving {}, {} m from you",
            format_point(e.position),
            format_point(e.velocity),
            num((e.position - o.position).norm())
        ),
        None => "not seen".to_string(),
    };
    let targets: Vec<String> = o
        .targets
        .iter()
        .map(|t| {
            let d = num((t.position - o.position).norm());
            format!("- {}: urgency {:.2}, {d} m from you", format_point(t.position), t.urgency)
        })
        .collect();
    vars.insert("agent_id", o.agent.to_string());
    vars.insert("position", format_point(o.position));
    vars.insert("velocity", format_point(o.velocity));
    vars.insert("current_goal", goal);
    vars.insert("pursuer", pursuer);
    vars.insert("targets", if targets.is_empty() { "- none".into() } else { targets.join("\n") });
    vars.insert("obstacles", obstacles(&o.rays));
}

/// The two closest range readings below the longest one ("1.2 m at 45 deg"), or "none near".
fn obstacles(rays: &[Real]) -> String {
    let max = rays.iter().copied().fold(0.0, Real::max);
    let step = 360.0 / rays.len().max(1) as Real;
    let mut hits: Vec<(Real, usize)> =
        rays.iter().enumerate().filter(|(_, r)| **r < max - 1e-6).map(|(k, r)| (*r, k)).collect();
    hits.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    if hits.is_empty() {
        return "none near".to_string();
    }
    let parts: Vec<String> = hits
        .iter()
        .take(2)
        .map(|(r, k)| format!("{} m at {} deg", num(*r), num(*k as Real * step)))
        .collect();
    format!("closest readings {}", parts.join(", "))
}

/// The pursuer from the global state (after the agents' and before the targets' entries).
fn global_pursuer(r: &Round<'_>) -> Option<(Vec2, Vec2)> {
    let k = 4 * r.ctx.observations.len();
    let s = r.ctx.state.get(k..k + 4)?;
    let p = vec2(s[0] as Real * r.ctx.half_width, s[1] as Real * r.ctx.half_width);
    // A parked pursuer (kind "none") sits outside the arena.
    (p.x.abs() <= r.ctx.half_width && p.y.abs() <= r.ctx.half_width)
        .then(|| (p, vec2(s[2] as Real, s[3] as Real)))
}

/// The chat messages of `ask`: the static part (system) then the per-call part (user).
pub fn render_messages(prompts: &PromptSet, r: &Round<'_>, ask: &Ask) -> Result<Vec<ChatMessage>, LlmError> {
    let mut vars = static_vars(r);
    let system = if ask.stage == Stage::Central {
        prompts.render("x_task", &vars)?
    } else {
        format!(
            "{}\n\n{}",
            prompts.render("x_task", &vars)?.trim_end(),
            prompts.render("cot", &vars)?.trim_end()
        )
    };
    match ask.stage {
        Stage::Central => central_vars(&mut vars, r),
        _ => {
            let o = r.ctx.observations.get(ask.agent).ok_or_else(|| LlmError::Template {
                template: template(ask.stage).into(),
                message: format!("no observation of agent {}", ask.agent),
            })?;
            agent_vars(&mut vars, r, o);
        }
    }
    if let Some(role) = ask.role {
        vars.insert("role", role.name().to_string());
        vars.insert("role_strategy", prompts.strategy(role).to_string());
    }
    if let Some((goal, _)) = ask.intent {
        let text = goal
            .and_then(|g| r.ctx.goal_points.get(g))
            .map_or_else(|| "none (your first answer was not usable)".to_string(), |&p| format_point(p));
        vars.insert("intent", text);
    }
    if ask.stage == Stage::Cons {
        let lines: Vec<String> = ask
            .neighbours
            .iter()
            .map(|n| {
                let intent = n
                    .intent
                    .and_then(|g| r.ctx.goal_points.get(g))
                    .map_or_else(|| "unknown".to_string(), |&p| format_point(p));
                format!(
                    "- UAV {} at {} moving {}, intends {intent}, role {}",
                    n.agent,
                    format_point(n.position),
                    format_point(n.velocity),
                    n.role.name()
                )
            })
            .collect();
        vars.insert("num_neighbours", lines.len().to_string());
        vars.insert("neighbours", if lines.is_empty() { "- none in reach".into() } else { lines.join("\n") });
    }
    if matches!(ask.stage, Stage::Ditto | Stage::Init) {
        let lines: Vec<String> = Role::set(r.roles)
            .iter()
            .map(|&role| format!("- {}: {}", role.name(), prompts.strategy(role)))
            .collect();
        vars.insert("role_list", lines.join("\n"));
    }
    let fixed_vars: Vec<&str> = STATIC_VARS.iter().chain(FIXED_VARS).copied().collect();
    let (user, fixed) = prompts.render_fixed(template(ask.stage), &vars, &fixed_vars)?;
    let user = user.trim_end().to_string();
    // The fixed part ends at a line break, where the tokenizer splits whatever follows.
    let fixed = user[..fixed.min(user.len())].rfind('\n').map_or(0, |k| k + 1);
    let mut messages = vec![ChatMessage { fixed: system.len(), ..ChatMessage::new("system", system) }];
    // Few-shot examples (llm.few_shot) go between the static part and the question, so the
    // system message stays a prefix shared by every request.
    let step = if ask.stage == Stage::Central { 0 } else { r.ctx.step };
    for e in prompts.few_shot().pick(
        ask.stage,
        ask.agent,
        step,
        r.ctx.goal_points,
        FEW_SHOT_TOLERANCE,
        Role::set(r.roles),
    ) {
        messages.push(ChatMessage::new("user", e.user.clone()));
        messages.push(ChatMessage::new("assistant", e.assistant.clone()));
    }
    messages.push(ChatMessage { fixed, ..ChatMessage::new("user", user) });
    Ok(messages)
}

fn central_vars(vars: &mut Vars, r: &Round<'_>) {
    let agents: Vec<String> = r
        .ctx
        .observations
        .iter()
        .map(|o| {
            format!("- UAV {} at {} moving {}", o.agent, format_point(o.position), format_point(o.velocity))
        })
        .collect();
    let pursuer = global_pursuer(r).map_or_else(
        || "none".to_string(),
        |(p, v)| format!("at {}, moving {}", format_point(p), format_point(v)),
    );
    let targets: Vec<String> = r.ctx.observations.first().map_or_else(Vec::new, |o| {
        o.targets
            .iter()
            .map(|t| format!("- {}: urgency {:.2}", format_point(t.position), t.urgency))
            .collect()
    });
    let lines: Vec<String> = (0..r.ctx.observations.len()).map(|k| format!("UAV {k}: [x, y]")).collect();
    vars.insert("agents", agents.join("\n"));
    vars.insert("pursuer", pursuer);
    vars.insert("targets", if targets.is_empty() { "- none".into() } else { targets.join("\n") });
    vars.insert("answer_lines", lines.join("\n"));
}

/// The shape an answer must have, for constrained decoding.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// "My priority is P, next target point is [x, y]", optionally after "My role is R. ".
    Intent {
        /// The roles a stage-1 or DITTO answer may name; empty for no role prefix (one-stage).
        roles: Vec<Role>,
    },
    /// "I recommend going to target [x, y]".
    Recommend,
    /// "UAV k: [x, y]" for k in 0..n, one per line.
    Lines(usize),
}

impl Shape {
    /// The shape of `ask`'s answer within a round of `roles` roles.
    pub fn of(ask: &Ask, r: &Round<'_>) -> Self {
        match ask.stage {
            Stage::OneStage => Shape::Intent { roles: Vec::new() },
            Stage::Init | Stage::Ditto => Shape::Intent { roles: Role::set(r.roles).to_vec() },
            Stage::Cons => Shape::Recommend,
            Stage::Central => Shape::Lines(r.ctx.observations.len()),
        }
    }

    /// A llama.cpp GBNF grammar accepting exactly the legal answers.
    pub fn gbnf(&self, grid: &[Vec2]) -> String {
        let points: Vec<String> = grid.iter().map(|&p| format!("\"{}\"", format_point(p))).collect();
        let point = format!("point ::= {}\n", points.join(" | "));
        match self {
            Shape::Intent { roles } => {
                let prefix = if roles.is_empty() {
                    String::new()
                } else {
                    let names: Vec<String> = roles.iter().map(|r| format!("\"{}\"", r.name())).collect();
                    format!("\"My role is \" ({}) \". \" ", names.join(" | "))
                };
                format!(
                    "root ::= {prefix}\"My priority is \" prio \", next target point is \" point\nprio ::= [a-zA-Z] [a-zA-Z' -]{{0,48}}\n{point}"
                )
            }
            Shape::Recommend => format!("root ::= \"I recommend going to target \" point\n{point}"),
            Shape::Lines(n) => {
                let lines: Vec<String> = (0..*n).map(|k| format!("\"UAV {k}: \" point \"\\n\"")).collect();
                format!("root ::= {}\n{point}", lines.join(" "))
            }
        }
    }

    /// A regular expression accepting exactly the legal answers (vLLM / SGLang `guided_regex`).
    pub fn regex(&self, grid: &[Vec2]) -> String {
        let esc = |s: &str| s.replace('[', "\\[").replace(']', "\\]").replace('.', "\\.");
        let points: Vec<String> = grid.iter().map(|&p| esc(&format_point(p))).collect();
        let point = format!("({})", points.join("|"));
        match self {
            Shape::Intent { roles } => {
                let prefix = if roles.is_empty() {
                    String::new()
                } else {
                    let names: Vec<&str> = roles.iter().map(|r| r.name()).collect();
                    format!("My role is ({})\\. ", names.join("|"))
                };
                format!("{prefix}My priority is [a-zA-Z][a-zA-Z' -]{{0,48}}, next target point is {point}")
            }
            Shape::Recommend => format!("I recommend going to target {point}"),
            Shape::Lines(n) => (0..*n).map(|k| format!("UAV {k}: {point}\\n")).collect(),
        }
    }
}
