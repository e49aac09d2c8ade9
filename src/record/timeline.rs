//! The per-decision timeline of a log: at every decision round, who went where (with role and
//! goal changes), and what the steps until the next round brought (reward, coverage, completed
//! targets, pursuer contacts, collisions).

use serde::Serialize;

use crate::decision::{Fallback, Role, Verdict};
use crate::env::RewardTerms;
use crate::math::Real;
use crate::world::GoalId;

use super::messages::TargetState;
use super::reader::EpisodeLog;

/// One agent's move in a round.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Move {
    /// The agent.
    pub agent: usize,
    /// Its role in this round.
    pub role: Role,
    /// Its role in the previous round (`None` in the first).
    pub previous_role: Option<Role>,
    /// Its goal before the round.
    pub previous_goal: GoalId,
    /// Its initial intent.
    pub intent: GoalId,
    /// Its final goal.
    pub goal: GoalId,
    /// The fallback rule used (`none` if the consensus answer was used).
    #[serde(serialize_with = "crate::decision::fallback_or_none::serialize")]
    pub fallback: Option<Fallback>,
    /// The LLM calls whose answer was unusable, as `stage verdict` (e.g. `cons illegal`).
    pub unusable: Vec<String>,
}

/// What the steps after a round (until the next one) brought.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Window {
    /// First step of the window.
    pub first_step: usize,
    /// Last step of the window (inclusive); less than `first_step` if no step was logged.
    pub last_step: usize,
    /// Sum of R.
    pub reward: Real,
    /// Sums of the components.
    pub terms: RewardTerms,
    /// Target-steps covered.
    pub covered: usize,
    /// Targets completed.
    pub completed: usize,
    /// Contacts with obstacles, walls or UAVs.
    pub collisions: usize,
    /// Contacts with the pursuer.
    pub pursuer_contacts: usize,
}

/// A decision round.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Round {
    /// Round index, from 0.
    pub round: usize,
    /// Steps taken before it.
    pub step: usize,
    /// Simulated time, in s.
    pub time: Real,
    /// The active targets when it was taken.
    pub targets: Vec<TargetState>,
    /// Every agent's move, by agent.
    pub moves: Vec<Move>,
    /// Agents whose role changed since the previous round.
    pub role_changes: usize,
    /// Agents whose goal changed in this round.
    pub goal_changes: usize,
    /// The steps until the next round.
    pub window: Window,
}

/// Builds the timeline of `log`.
pub fn timeline(log: &EpisodeLog) -> Vec<Round> {
    let mut rounds: Vec<Round> = Vec::new();
    let mut roles: Vec<Option<Role>> = vec![None; log.start.agents];
    for d in &log.decisions {
        if rounds.last().is_none_or(|r| r.round != d.round) {
            let targets = match d.step {
                0 => log.start.initial_targets.clone(),
                s => log.states.get(s - 1).map(|st| st.targets.clone()).unwrap_or_default(),
            };
            rounds.push(Round {
                round: d.round,
                step: d.step,
                time: d.time,
                targets,
                moves: Vec::new(),
                role_changes: 0,
                goal_changes: 0,
                window: Window::default(),
            });
        }
        let Some(round) = rounds.last_mut() else { continue };
        let previous_role = roles.get(d.agent).copied().flatten();
        if let Some(r) = roles.get_mut(d.agent) {
            *r = Some(d.role);
        }
        round.role_changes += usize::from(previous_role.is_some_and(|p| p != d.role));
        round.goal_changes += usize::from(d.previous_goal != d.goal);
        round.moves.push(Move {
            agent: d.agent,
            role: d.role,
            previous_role,
            previous_goal: d.previous_goal,
            intent: d.intent,
            goal: d.goal,
            fallback: d.fallback,
            unusable: d
                .calls
                .iter()
                .filter(|c| c.verdict != Verdict::Parsed)
                .map(|c| format!("{} {}", c.stage, c.verdict))
                .collect(),
        });
    }
    let last_step = log.states.last().map_or(0, |s| s.step);
    let starts: Vec<usize> = rounds.iter().map(|r| r.step).collect();
    for (k, round) in rounds.iter_mut().enumerate() {
        let until = starts.get(k + 1).copied().unwrap_or(last_step);
        let mut w = Window { first_step: round.step + 1, last_step: until, ..Window::default() };
        // States are in step order with state k at index k - 1 (the reader checks this).
        for s in log.states.iter().skip(round.step).take(until.saturating_sub(round.step)) {
            w.reward += s.reward.total;
            w.terms.add(&s.reward.terms());
            w.covered += s.events.covered;
            w.completed += s.events.completed;
            w.collisions += s.events.collisions;
            w.pursuer_contacts += s.events.pursuer_contacts;
        }
        round.window = w;
    }
    rounds
}

/// `g4 (8, -8)`: a goal and its position.
pub fn goal_label(log: &EpisodeLog, g: GoalId) -> String {
    match log.start.goal_points.get(g) {
        Some(p) => format!("g{g} ({}, {})", short(p.x), short(p.y)),
        None => format!("g{g}"),
    }
}

/// A number with at most one decimal, without a trailing `.0`.
fn short(v: Real) -> String {
    let s = format!("{v:.1}");
    s.strip_suffix(".0").map_or(s.clone(), str::to_string)
}

/// The timeline as text, one block per round.
pub fn render_timeline(log: &EpisodeLog, rounds: &[Round]) -> String {
    let mut s = String::new();
    for r in rounds {
        s.push_str(&format!(
            "round {}  step {}  t {:.1} s  ({} role changes, {} goal changes)\n",
            r.round, r.step, r.time, r.role_changes, r.goal_changes
        ));
        let mut goals: Vec<GoalId> = r.moves.iter().map(|m| m.goal).collect();
        goals.sort_unstable();
        goals.dedup();
        for g in goals {
            let target = r.targets.iter().find(|t| t.goal == g);
            let tag = target.map_or(String::new(), |t| format!(" target, urgency {:.2}", t.urgency));
            let who: Vec<String> = r.moves.iter().filter(|m| m.goal == g).map(move_label).collect();
            s.push_str(&format!("  -> {}{tag}: {}\n", goal_label(log, g), who.join(", ")));
        }
        let w = &r.window;
        if w.last_step >= w.first_step {
            // The mean step is what the default episode return (window-mean) adds for the window.
            let mean = w.reward / (w.last_step + 1 - w.first_step) as Real;
            s.push_str(&format!(
                "  steps {}-{}: reward {:.3} (mean {:.3} per step) | covered {} target-steps, completed {} | pursuer contacts {} | collisions {}\n",
                w.first_step, w.last_step, w.reward, mean, w.covered, w.completed, w.pursuer_contacts, w.collisions
            ));
        }
    }
    s
}

fn move_label(m: &Move) -> String {
    let mut notes = Vec::new();
    if let Some(p) = m.previous_role.filter(|&p| p != m.role) {
        notes.push(format!("was {}", p.name().to_lowercase()));
    }
    if m.previous_goal != m.goal {
        notes.push(format!("from g{}", m.previous_goal));
    }
    if m.intent != m.goal {
        notes.push(format!("intent g{}", m.intent));
    }
    if let Some(f) = m.fallback {
        notes.push(format!("fallback {f}"));
    }
    notes.extend(m.unusable.iter().map(|u| format!("{u} reply")));
    let role = m.role.name().to_lowercase();
    if notes.is_empty() {
        format!("uav {} {role}", m.agent)
    } else {
        format!("uav {} {role} ({})", m.agent, notes.join("; "))
    }
}
