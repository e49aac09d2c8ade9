//! Few-shot examples (the paper's capacity-migration corpus: rho of L hand-labelled examples go
//! before the real question): [`FewShotSet`] parses `prompts/few_shot.md` into (question, answer)
//! pairs per stage and picks the ones a call shows.
//!
//! The file's layout: free text first (what the examples are and how they were made), then one
//! `## init` or `## cons` section per example, each with a `### user` block (the question, in the
//! shape `y_init.md` / `y_cons.md` render) and an `### assistant` block (the answer, reasoning
//! first, the answer sentence last). The text is literal: no placeholders.
//!
//! Picking is deterministic (no randomness): the examples of the call's stage whose answer names
//! a goal of the round's grid, starting at `(agent + step) mod count`, so agents and rounds see
//! different examples while a re-run sees the same ones.

use crate::decision::{Role, Stage};
use crate::math::{Real, Vec2};

use super::error::LlmError;
use super::parse::{Reading, read_intent, read_recommendation, read_role};

/// One example: the question and the answer a teacher should give.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FewShot {
    /// `init` or `cons`.
    pub stage: Stage,
    /// The user message.
    pub user: String,
    /// The assistant message.
    pub assistant: String,
}

/// Every example of the file, and how many a call shows.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FewShotSet {
    examples: Vec<FewShot>,
    per_call: usize,
}

fn bad(message: String) -> LlmError {
    LlmError::Template { template: "few_shot".into(), message }
}

/// The stage whose examples serve `stage` (one-stage, DITTO and CoNavGPT questions have other
/// shapes: they get none).
fn source_stage(stage: Stage) -> Option<Stage> {
    match stage {
        Stage::Init => Some(Stage::Init),
        Stage::Cons => Some(Stage::Cons),
        Stage::OneStage | Stage::Ditto | Stage::Central => None,
    }
}

impl FewShotSet {
    /// Parses the file's text; a section without both blocks, or an unknown stage, is an error.
    pub fn parse(text: &str) -> Result<Self, LlmError> {
        let mut examples = Vec::new();
        let mut current: Option<(Stage, Option<String>, Option<String>)> = None;
        let mut block: Option<&str> = None;
        let mut finish = |cur: Option<(Stage, Option<String>, Option<String>)>, n: usize| {
            if let Some((stage, user, assistant)) = cur {
                match (user.map(|u| u.trim().to_string()), assistant.map(|a| a.trim().to_string())) {
                    (Some(user), Some(assistant)) if !user.is_empty() && !assistant.is_empty() => {
                        examples.push(FewShot { stage, user, assistant });
                        Ok(())
                    }
                    _ => Err(bad(format!("example {n} needs a `### user` and an `### assistant` block"))),
                }
            } else {
                Ok(())
            }
        };
        let mut n = 0;
        for line in text.lines() {
            if let Some(head) = line.strip_prefix("## ") {
                finish(current.take(), n)?;
                n += 1;
                let stage = match head.trim() {
                    "init" => Stage::Init,
                    "cons" => Stage::Cons,
                    other => return Err(bad(format!("unknown section `## {other}` (init or cons)"))),
                };
                current = Some((stage, None, None));
                block = None;
            } else if let Some(head) = line.strip_prefix("### ") {
                let Some(cur) = current.as_mut() else {
                    return Err(bad(format!("`### {}` outside an example", head.trim())));
                };
                block = match head.trim() {
                    "user" => Some("user"),
                    "assistant" => Some("assistant"),
                    other => return Err(bad(format!("unknown block `### {other}` (user or assistant)"))),
                };
                let slot = if block == Some("user") { &mut cur.1 } else { &mut cur.2 };
                *slot = Some(String::new());
            } else if let (Some(cur), Some(b)) = (current.as_mut(), block) {
                let slot = if b == "user" { &mut cur.1 } else { &mut cur.2 };
                if let Some(s) = slot.as_mut() {
                    s.push_str(line);
                    s.push('\n');
                }
            }
        }
        finish(current.take(), n)?;
        Ok(Self { examples, per_call: 0 })
    }

    /// Shows `n` examples per call (0 = none, the default).
    pub fn set_per_call(&mut self, n: usize) {
        self.per_call = n;
    }

    /// Examples per call.
    pub fn per_call(&self) -> usize {
        self.per_call
    }

    /// Every example, in file order.
    pub fn examples(&self) -> &[FewShot] {
        &self.examples
    }

    /// The examples a call of `stage` by `agent` at `step` shows: up to [`Self::per_call`] of the
    /// stage's examples whose answer names a point of `grid` (within `tol`) and no role outside
    /// `roles` (a stage-1 answer's "My role is R."), in rotation.
    pub fn pick(
        &self,
        stage: Stage,
        agent: usize,
        step: usize,
        grid: &[Vec2],
        tol: Real,
        roles: &[Role],
    ) -> Vec<&FewShot> {
        let Some(source) = source_stage(stage).filter(|_| self.per_call > 0) else { return Vec::new() };
        let usable: Vec<&FewShot> = self
            .examples
            .iter()
            .filter(|e| e.stage == source)
            .filter(|e| {
                let point = match source {
                    Stage::Cons => read_recommendation(&e.assistant),
                    _ => read_intent(&e.assistant).map(|(_, p)| p),
                };
                let role_fits = read_role(&e.assistant, &Role::ALL).is_none_or(|r| roles.contains(&r));
                Reading::of(point, grid, tol).goal().is_some() && role_fits
            })
            .collect();
        if usable.is_empty() {
            return Vec::new();
        }
        let start = agent.wrapping_add(step) % usable.len();
        (0..self.per_call.min(usable.len())).map(|k| usable[(start + k) % usable.len()]).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::vec2;

    const TEXT: &str = "Intro text, ignored.\n\n## init\n### user\nQ1\n### assistant\nThinking.\nMy priority is urgency, next target point is [8, 8]\n\n## cons\n### user\nQ2\n### assistant\nI recommend going to target [0, 0]\n\n## init\n### user\nQ3\n### assistant\nMy role is Coordinator. My priority is safety, next target point is [5, 5]\n";

    #[test]
    fn sections_parse_into_examples() {
        let set = FewShotSet::parse(TEXT).unwrap();
        assert_eq!(set.examples().len(), 3);
        assert_eq!(set.examples()[0].stage, Stage::Init);
        assert_eq!(set.examples()[0].user, "Q1");
        assert!(set.examples()[0].assistant.ends_with("[8, 8]"));
        assert_eq!(set.examples()[1].stage, Stage::Cons);
        assert!(FewShotSet::parse("## init\n### user\nQ\n").is_err());
        assert!(FewShotSet::parse("## plan\n### user\nQ\n### assistant\nA\n").is_err());
    }

    #[test]
    fn picks_only_examples_legal_on_the_grid_and_none_when_off() {
        let mut set = FewShotSet::parse(TEXT).unwrap();
        let all = Role::set(3);
        let grid = [vec2(8.0, 8.0), vec2(0.0, 0.0)];
        assert!(set.pick(Stage::Init, 0, 0, &grid, 0.5, all).is_empty(), "per_call 0 shows none");
        set.set_per_call(1);
        // [5, 5] is not on this grid, so stage 1 always shows the first example.
        for agent in 0..4 {
            let p = set.pick(Stage::Init, agent, 50, &grid, 0.5, all);
            assert_eq!(p.len(), 1);
            assert_eq!(p[0].user, "Q1");
        }
        assert_eq!(set.pick(Stage::Cons, 3, 0, &grid, 0.5, all)[0].user, "Q2");
        assert!(set.pick(Stage::OneStage, 0, 0, &grid, 0.5, all).is_empty(), "one-stage has its own shape");
        assert!(set.pick(Stage::Ditto, 0, 0, &grid, 0.5, all).is_empty());
        // Both stage-1 examples legal: agents rotate through them.
        let wide = [vec2(8.0, 8.0), vec2(5.0, 5.0)];
        let a = set.pick(Stage::Init, 0, 0, &wide, 0.5, all)[0].user.clone();
        let b = set.pick(Stage::Init, 1, 0, &wide, 0.5, all)[0].user.clone();
        assert_ne!(a, b);
        // With two roles (Commander, Executor) the Coordinator example is not shown.
        for agent in 0..4 {
            assert_eq!(set.pick(Stage::Init, agent, 0, &wide, 0.5, Role::set(2))[0].user, "Q1");
        }
    }
}
