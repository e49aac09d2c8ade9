//! The two answer sentences of the two-stage consensus, written and read back.
//!
//! Stage 1: "My priority is P, next target point is [x, y]". Stage 2: "I recommend going to
//! target [x, y]". Parsing here is exact-format; a reply is mapped to a goal only when its point
//! is within a tolerance of a point of G.

use crate::math::{Real, Vec2, vec2};
use crate::world::GoalId;

/// A coordinate as the prompts write it: integers bare ("8", "-8"), others with one decimal.
fn format_coord(x: Real) -> String {
    let r = (x * 10.0).round() / 10.0;
    if r.fract() == 0.0 { format!("{}", r as i64) } else { format!("{r:.1}") }
}

/// "[x, y]".
pub fn format_point(p: Vec2) -> String {
    format!("[{}, {}]", format_coord(p.x), format_coord(p.y))
}

/// "My priority is {priority}, next target point is [x, y]".
pub fn intent_sentence(priority: &str, p: Vec2) -> String {
    format!("My priority is {priority}, next target point is {}", format_point(p))
}

/// "I recommend going to target [x, y]".
pub fn recommend_sentence(p: Vec2) -> String {
    format!("I recommend going to target {}", format_point(p))
}

/// Parses the first "[x, y]" after `after` in `text`.
fn parse_point_after(text: &str, after: &str) -> Option<Vec2> {
    let rest = &text[text.find(after)? + after.len()..];
    let open = rest.find('[')?;
    let close = open + rest[open..].find(']')?;
    let mut it = rest[open + 1..close].split(',').map(|s| s.trim().parse::<Real>());
    let (x, y) = (it.next()?.ok()?, it.next()?.ok()?);
    if it.next().is_some() || !x.is_finite() || !y.is_finite() {
        return None;
    }
    Some(vec2(x, y))
}

/// Reads a stage-1 sentence back into (priority, point).
pub fn parse_intent(text: &str) -> Option<(String, Vec2)> {
    let start = text.find("My priority is ")? + "My priority is ".len();
    let end = start + text[start..].find(", next target point is")?;
    let p = parse_point_after(text, "next target point is")?;
    Some((text[start..end].trim().to_string(), p))
}

/// Reads a stage-2 sentence back into its point.
pub fn parse_recommendation(text: &str) -> Option<Vec2> {
    parse_point_after(text, "I recommend going to target")
}

/// The goal of G within `tol` m of `p`, if any (the nearest one).
pub fn goal_of(p: Vec2, grid: &[Vec2], tol: Real) -> Option<GoalId> {
    grid.iter()
        .enumerate()
        .map(|(g, q)| (g, (p - q).norm()))
        .filter(|&(_, d)| d <= tol)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(g, _)| g)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sentences_round_trip() {
        let s = intent_sentence("the most urgent target", vec2(8.0, -8.0));
        assert_eq!(s, "My priority is the most urgent target, next target point is [8, -8]");
        let (p, pt) = parse_intent(&s).unwrap();
        assert_eq!((p.as_str(), pt), ("the most urgent target", vec2(8.0, -8.0)));
        let r = recommend_sentence(vec2(0.0, 2.5));
        assert_eq!(r, "I recommend going to target [0, 2.5]");
        assert_eq!(parse_recommendation(&r), Some(vec2(0.0, 2.5)));
    }

    #[test]
    fn malformed_replies_do_not_parse() {
        assert_eq!(parse_recommendation("I recommend going to target [8]"), None);
        assert_eq!(parse_recommendation("I recommend going to target [8, x]"), None);
        assert_eq!(parse_recommendation("go to [8, 8]"), None);
        assert_eq!(parse_intent("My priority is speed"), None);
    }

    #[test]
    fn points_map_to_goals_only_within_tolerance() {
        let grid = [vec2(-8.0, 0.0), vec2(0.0, 0.0), vec2(8.0, 0.0)];
        assert_eq!(goal_of(vec2(0.2, 0.0), &grid, 0.5), Some(1));
        assert_eq!(goal_of(vec2(4.0, 0.0), &grid, 0.5), None);
    }
}
