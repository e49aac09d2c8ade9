//! Tolerant reading of LLM answers: the two sentences ("My priority is P, next target point is
//! [x, y]" and "I recommend going to target [x, y]"), DITTO's "My role is R", and CoNavGPT's
//! "UAV k: [x, y]" lines, whatever the spacing, case, brackets or words around them, and after
//! any chain of thought (the last answer wins). A point is legal only when it is a goal of G.
//!
//! What is not tolerated, on purpose: no keyword at all, a point written as "#8, #8" or "region 8"
//! (the paper's examples of illegal output), or more than two coordinates.

use crate::decision::{Role, Stage};
use crate::math::{Real, Vec2, vec2};
use crate::world::GoalId;

use crate::reason::goal_of;

/// Keywords after which a stage-1 answer writes its point, strongest first.
const INTENT_KEYS: &[&str] =
    &["next target point is", "target point is", "next target is", "next target point:"];
/// Keywords after which a stage-2 answer writes its point.
const RECOMMEND_KEYS: &[&str] =
    &["recommend going to target", "recommend going to", "recommend target", "going to target"];
/// How far after a keyword the point may start, in bytes (room for "the target at").
const SLACK: usize = 40;

/// How an answer reads.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Reading {
    /// A point that is a goal of G.
    Legal(GoalId),
    /// A point, but not one of G.
    OffGrid(Vec2),
    /// No answer sentence with a point.
    NoAnswer,
}

impl Reading {
    /// The goal, when legal.
    pub fn goal(self) -> Option<GoalId> {
        match self {
            Reading::Legal(g) => Some(g),
            _ => None,
        }
    }

    /// Reads an optional point against the goal grid.
    pub fn of(point: Option<Vec2>, grid: &[Vec2], tol: Real) -> Self {
        match point {
            None => Reading::NoAnswer,
            Some(p) => goal_of(p, grid, tol).map_or(Reading::OffGrid(p), Reading::Legal),
        }
    }
}

/// Lowercase ASCII copy with the same byte offsets as `text` (non-ASCII bytes stay), the Unicode
/// minus sign (3 bytes) read as `  -`.
fn fold(text: &str) -> String {
    text.replace('\u{2212}', "  -").to_ascii_lowercase()
}

/// A number at the start of `s`: `-?\d+(\.\d+)?`, and the bytes it took.
fn number(s: &str) -> Option<(Real, usize)> {
    let b = s.as_bytes();
    let mut i = 0;
    if i < b.len() && (b[i] == b'-' || b[i] == b'+') {
        i += 1;
    }
    let digits = i;
    while i < b.len() && b[i].is_ascii_digit() {
        i += 1;
    }
    if i == digits {
        return None;
    }
    if i + 1 < b.len() && b[i] == b'.' && b[i + 1].is_ascii_digit() {
        i += 1;
        while i < b.len() && b[i].is_ascii_digit() {
            i += 1;
        }
    }
    s[..i].parse::<Real>().ok().filter(|v| v.is_finite()).map(|v| (v, i))
}

fn skip_ws(s: &str, mut i: usize) -> usize {
    while i < s.len() && s.as_bytes()[i].is_ascii_whitespace() {
        i += 1;
    }
    i
}

/// A point starting within [`SLACK`] bytes of the start of `s`: `[x, y]`, `(x, y)`, `x, y`,
/// `[x y]`, `[x; y]`. A number right after `#` is not a coordinate.
fn point_near(s: &str) -> Option<Vec2> {
    let b = s.as_bytes();
    let limit = b.len().min(SLACK);
    let mut i = 0;
    while i < limit {
        let c = b[i];
        let starts_number =
            c.is_ascii_digit() || ((c == b'-' || c == b'+') && b.get(i + 1).is_some_and(u8::is_ascii_digit));
        if c == b'[' || c == b'(' || starts_number {
            break;
        }
        if c == b'\n' && i > 0 && b[i - 1] == b'\n' {
            return None;
        }
        i += 1;
    }
    if i >= limit {
        return None;
    }
    if i > 0 && b[i - 1] == b'#' {
        return None;
    }
    let close = match b[i] {
        b'[' => Some(b']'),
        b'(' => Some(b')'),
        _ => None,
    };
    if close.is_some() {
        i = skip_ws(s, i + 1);
    }
    if i > 0 && b[i - 1] == b'#' {
        return None;
    }
    let (x, n) = number(&s[i..])?;
    i = skip_ws(s, i + n);
    if i < b.len() && (b[i] == b',' || b[i] == b';') {
        i = skip_ws(s, i + 1);
    }
    if i < b.len() && b[i] == b'#' {
        return None;
    }
    let (y, n) = number(&s[i..])?;
    i = skip_ws(s, i + n);
    // A third coordinate inside the brackets makes it something else.
    if close.is_some() && i < b.len() && (b[i] == b',' || b[i] == b';') {
        let j = skip_ws(s, i + 1);
        if number(&s[j..]).is_some() {
            return None;
        }
    }
    Some(vec2(x, y))
}

/// The point after the last keyword occurrence that has one (a chain of thought may come first).
fn point_after_last(folded: &str, keys: &[&str]) -> Option<(usize, Vec2)> {
    let mut hits: Vec<(usize, usize)> = Vec::new();
    for k in keys {
        hits.extend(folded.match_indices(k).map(|(at, m)| (at, at + m.len())));
    }
    // Latest end first; of keywords ending together ("next target point is" and "target point
    // is") the longest, so the priority phrase stops before it.
    hits.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    hits.into_iter().find_map(|(at, end)| point_near(&folded[end..]).map(|p| (at, p)))
}

/// A stage-1 answer: the priority phrase (may be empty) and the point.
pub fn read_intent(text: &str) -> Option<(String, Vec2)> {
    let folded = fold(text);
    let (at, p) = point_after_last(&folded, INTENT_KEYS)?;
    let head = &folded[..at];
    let priority = head
        .rfind("priority is")
        .map(|k| {
            let start = k + "priority is".len();
            // The original text's casing; offsets are shared with the folded copy.
            let raw = text.get(start..at).unwrap_or("");
            raw.trim().trim_end_matches(',').trim().to_string()
        })
        .filter(|p| !p.contains('\n'))
        .unwrap_or_default();
    Some((priority, p))
}

/// A stage-2 answer's point.
pub fn read_recommendation(text: &str) -> Option<Vec2> {
    point_after_last(&fold(text), RECOMMEND_KEYS).map(|(_, p)| p)
}

/// The goal an answer to a call of `stage` names: stage 1, one-stage and DITTO answers by their
/// intent sentence ([`read_intent`]), stage 2 by its recommendation ([`read_recommendation`]),
/// read against the goal grid; the central plan names one point per agent ([`read_assignments`])
/// and has no single reading (`NoAnswer`).
pub fn read_answer(stage: Stage, text: &str, grid: &[Vec2], tol: Real) -> Reading {
    let point = match stage {
        Stage::Init | Stage::OneStage | Stage::Ditto => read_intent(text).map(|(_, p)| p),
        Stage::Cons => read_recommendation(text),
        Stage::Central => None,
    };
    Reading::of(point, grid, tol)
}

/// A self-chosen role (DITTO's, and RALLY's stage-1 proposal): the last "role is R" / "role: R"
/// naming one of `allowed`.
pub fn read_role(text: &str, allowed: &[Role]) -> Option<Role> {
    let folded = fold(text);
    let mut best: Option<(usize, Role)> = None;
    for key in ["role is", "role:"] {
        for (at, m) in folded.match_indices(key) {
            let mut rest = folded[at + m.len()..].trim_start_matches([' ', '*', '"', '\'', '`']);
            for article in ["a ", "an ", "the "] {
                rest = rest.strip_prefix(article).unwrap_or(rest);
            }
            if let Some(r) = Role::ALL.iter().find(|r| rest.starts_with(&r.name().to_ascii_lowercase()))
                && allowed.contains(r)
                && best.is_none_or(|(b, _)| at > b)
            {
                best = Some((at, *r));
            }
        }
    }
    best.map(|(_, r)| r)
}

/// CoNavGPT's assignment lines "UAV k: [x, y]" (also "uav #k", "agent k", "drone k", with `:`,
/// `->`, `=` or words between): the point of each of `n` agents, the last line per agent winning.
pub fn read_assignments(text: &str, n: usize) -> Vec<Option<Vec2>> {
    let mut out = vec![None; n];
    for line in fold(text).lines() {
        for key in ["uav", "agent", "drone"] {
            for (at, m) in line.match_indices(key) {
                let rest = line[at + m.len()..].trim_start().trim_start_matches('#').trim_start();
                let digits = rest.bytes().take_while(u8::is_ascii_digit).count();
                let Ok(k) = rest[..digits].parse::<usize>() else { continue };
                let after = rest[digits..].trim_start_matches([':', '-', '>', '=', ' ', '\t']);
                if let (true, Some(p)) = (k < n, point_near(after)) {
                    out[k] = Some(p);
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_answer_reads_by_its_stage() {
        let grid = [vec2(-8.0, -8.0), vec2(0.0, 0.0), vec2(8.0, 8.0)];
        let both = "My priority is x, next target point is [8, 8]. I recommend going to target [0, 0]";
        // Stage 1, one-stage and DITTO read the intent; stage 2 the recommendation.
        for stage in [Stage::Init, Stage::OneStage, Stage::Ditto] {
            assert_eq!(read_answer(stage, both, &grid, 0.5), Reading::Legal(2));
        }
        assert_eq!(read_answer(Stage::Cons, both, &grid, 0.5), Reading::Legal(1));
        // The central plan has no single reading; a point off G is not a goal.
        assert_eq!(read_answer(Stage::Central, both, &grid, 0.5), Reading::NoAnswer);
        let off = "I recommend going to target [3, 3]";
        assert_eq!(read_answer(Stage::Cons, off, &grid, 0.5), Reading::OffGrid(vec2(3.0, 3.0)));
        assert_eq!(read_answer(Stage::Init, off, &grid, 0.5), Reading::NoAnswer);
    }

    #[test]
    fn intents_read_through_spacing_brackets_and_thought() {
        let p = |t: &str| read_intent(t).map(|(_, p)| p);
        assert_eq!(
            read_intent("My priority is the most urgent target, next target point is [8, -8]"),
            Some(("the most urgent target".to_string(), vec2(8.0, -8.0)))
        );
        assert_eq!(p("my priority is safety,next target point is[8,-8]."), Some(vec2(8.0, -8.0)));
        assert_eq!(p("MY PRIORITY IS X, NEXT TARGET POINT IS ( 0 , 8 )"), Some(vec2(0.0, 8.0)));
        assert_eq!(p("Next target point is 8, 8"), Some(vec2(8.0, 8.0)));
        assert_eq!(p("next target point is [-8.0 0.0]"), Some(vec2(-8.0, 0.0)));
        let cot = "The enemy is near [8, 8], so the next target point is [8, 8] would be unsafe.\n\
                   My priority is evading, next target point is [-8, 8]";
        assert_eq!(p(cot), Some(vec2(-8.0, 8.0)));
        assert_eq!(p("My priority is x, next target point is \u{2212}8, 0"), Some(vec2(-8.0, 0.0)));
    }

    #[test]
    fn recommendations_read_with_extra_words() {
        assert_eq!(read_recommendation("I recommend going to target [0, 8]"), Some(vec2(0.0, 8.0)));
        assert_eq!(
            read_recommendation("So, I recommend going to the target at [ -8 , 8 ]!"),
            Some(vec2(-8.0, 8.0))
        );
        assert_eq!(read_recommendation("**I recommend going to target (8,0)**"), Some(vec2(8.0, 0.0)));
    }

    #[test]
    fn the_papers_illegal_outputs_stay_illegal() {
        assert_eq!(read_recommendation("I suggest going to target point #8, #8."), None);
        assert_eq!(read_recommendation("I recommend going to region 8"), None);
        assert_eq!(read_recommendation("go to [8, 8]"), None);
        assert_eq!(read_recommendation("I recommend going to target [8, 8, 1]"), None);
        assert_eq!(read_recommendation(""), None);
        assert_eq!(read_intent("My priority is speed"), None);
    }

    #[test]
    fn readings_check_the_grid() {
        let grid = [vec2(-8.0, 0.0), vec2(0.0, 0.0), vec2(8.0, 0.0)];
        assert_eq!(Reading::of(Some(vec2(8.2, 0.0)), &grid, 0.5), Reading::Legal(2));
        assert_eq!(Reading::of(Some(vec2(4.0, 0.0)), &grid, 0.5), Reading::OffGrid(vec2(4.0, 0.0)));
        assert_eq!(Reading::of(None, &grid, 0.5), Reading::NoAnswer);
    }

    #[test]
    fn roles_and_assignments() {
        let all = Role::set(4);
        assert_eq!(read_role("My role is Coordinator. My priority is x", all), Some(Role::Coordinator));
        assert_eq!(read_role("role: **commander**", all), Some(Role::Commander));
        assert_eq!(read_role("My role is Decoy.", Role::set(3)), None);
        assert_eq!(read_role("no role here", all), None);
        let text = "Plan: UAV 0 -> [8, 8] maybe.\nUAV 0: [8, 8]\nuav #1: [-8, 0]\nAgent 2 goes to (0, 8)\nUAV 9: [8, 8]";
        assert_eq!(
            read_assignments(text, 4),
            vec![Some(vec2(8.0, 8.0)), Some(vec2(-8.0, 0.0)), Some(vec2(0.0, 8.0)), None]
        );
    }
}
