//! Prompt templates: text with `{name}` placeholders (`{{` and `}}` for literal braces), the set of
//! templates the LLM policies use ([`PromptSet`]: `prompts/*.md`, built in or from a directory),
//! and strict rendering: a template naming a placeholder its kind does not offer fails to load,
//! and rendering without a value for a placeholder fails.

use crate::decision::Role;
use std::collections::BTreeMap;
use std::path::Path;

use super::error::LlmError;
use super::few_shot::FewShotSet;

/// Placeholders that are the same for every agent of a run: the only ones the static part (task
/// and chain of thought) may use, so that its text is a prefix shared by every request.
pub const STATIC_VARS: &[&str] = &[
    "num_agents",
    "arena_width",
    "min_formation",
    "max_formation",
    "cover_radius",
    "comm_radius",
    "enemy_radius",
    "goal_points",
];

/// What o_i gives a per-agent prompt, on top of [`STATIC_VARS`].
const AGENT_VARS: &[&str] =
    &["agent_id", "position", "velocity", "current_goal", "pursuer", "targets", "obstacles"];

/// The templates, by file name (without `.md`), with the placeholders each may use beyond
/// [`STATIC_VARS`] (and, for per-agent ones, the agent's own state).
const KINDS: &[(&str, bool, &[&str])] = &[
    ("x_task", false, &[]),
    ("cot", false, &[]),
    ("y_init", true, &["role_list"]),
    ("y_cons", true, &["role", "role_strategy", "intent", "neighbours", "num_neighbours"]),
    ("one_stage", true, &["role", "role_strategy"]),
    ("ditto", true, &["role_list"]),
    ("conavgpt", false, &["agents", "pursuer", "targets", "answer_lines"]),
];

/// The built-in templates (`prompts/`), embedded so the binary works from any directory.
const BUILT_IN: &[(&str, &str)] = &[
    ("x_task", include_str!("../../prompts/x_task.md")),
    ("cot", include_str!("../../prompts/cot.md")),
    ("y_init", include_str!("../../prompts/y_init.md")),
    ("y_cons", include_str!("../../prompts/y_cons.md")),
    ("one_stage", include_str!("../../prompts/one_stage.md")),
    ("ditto", include_str!("../../prompts/ditto.md")),
    ("conavgpt", include_str!("../../prompts/conavgpt.md")),
    ("roles", include_str!("../../prompts/roles.md")),
    ("few_shot", include_str!("../../prompts/few_shot.md")),
];

#[derive(Clone, Debug, PartialEq)]
enum Part {
    Text(String),
    Var(String),
}

/// A parsed template.
#[derive(Clone, Debug, PartialEq)]
pub struct Template {
    name: String,
    parts: Vec<Part>,
}

/// Placeholder values by name.
pub type Vars = BTreeMap<&'static str, String>;

fn bad(template: &str, message: String) -> LlmError {
    LlmError::Template { template: template.to_string(), message }
}

impl Template {
    /// Parses `text`; every placeholder must be one of `allowed`.
    pub fn parse(name: &str, text: &str, allowed: &[&str]) -> Result<Self, LlmError> {
        let mut parts = Vec::new();
        let mut lit = String::new();
        let mut chars = text.char_indices().peekable();
        while let Some((at, c)) = chars.next() {
            match c {
                '{' if chars.peek().map(|p| p.1) == Some('{') => {
                    chars.next();
                    lit.push('{');
                }
                '}' if chars.peek().map(|p| p.1) == Some('}') => {
                    chars.next();
                    lit.push('}');
                }
                '{' => {
                    let rest = &text[at + 1..];
                    let end =
                        rest.find('}').ok_or_else(|| bad(name, format!("unclosed `{{` at byte {at}")))?;
                    let var = &rest[..end];
                    let ok = !var.is_empty()
                        && var.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_');
                    if !ok {
                        return Err(bad(
                            name,
                            format!("malformed placeholder `{{{var}}}` (write `{{{{` for a brace)"),
                        ));
                    }
                    if !allowed.contains(&var) {
                        return Err(bad(
                            name,
                            format!("unknown placeholder `{{{var}}}` (allowed: {})", allowed.join(", ")),
                        ));
                    }
                    if !lit.is_empty() {
                        parts.push(Part::Text(std::mem::take(&mut lit)));
                    }
                    parts.push(Part::Var(var.to_string()));
                    for _ in 0..=var.len() {
                        chars.next();
                    }
                }
                '}' => return Err(bad(name, format!("lone `}}` at byte {at} (write `}}}}`)"))),
                c => lit.push(c),
            }
        }
        if !lit.is_empty() {
            parts.push(Part::Text(lit));
        }
        Ok(Self { name: name.to_string(), parts })
    }

    /// The template's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The placeholders it uses, in order of appearance (repeats included).
    pub fn placeholders(&self) -> impl Iterator<Item = &str> {
        self.parts.iter().filter_map(|p| match p {
            Part::Var(v) => Some(v.as_str()),
            Part::Text(_) => None,
        })
    }

    /// Fills every placeholder from `vars`; a placeholder without a value is an error.
    pub fn render(&self, vars: &Vars) -> Result<String, LlmError> {
        let mut out = String::new();
        for p in &self.parts {
            match p {
                Part::Text(t) => out.push_str(t),
                Part::Var(v) => match vars.get(v.as_str()) {
                    Some(value) => out.push_str(value),
                    None => return Err(bad(&self.name, format!("no value for placeholder `{{{v}}}`"))),
                },
            }
        }
        Ok(out)
    }

    /// Bytes of the rendering before the first placeholder not in `fixed` (all of it when
    /// there is none).
    pub fn fixed_len(&self, vars: &Vars, fixed: &[&str]) -> usize {
        let mut n = 0;
        for p in &self.parts {
            match p {
                Part::Text(t) => n += t.len(),
                Part::Var(v) if fixed.contains(&v.as_str()) => {
                    n += vars.get(v.as_str()).map_or(0, String::len)
                }
                Part::Var(_) => break,
            }
        }
        n
    }
}

/// Every template of the LLM policies, checked at load time.
#[derive(Clone, Debug)]
pub struct PromptSet {
    templates: BTreeMap<&'static str, Template>,
    strategies: [String; 4],
    few_shot: FewShotSet,
}

impl PromptSet {
    /// The built-in templates of `prompts/`.
    pub fn built_in() -> Result<Self, LlmError> {
        Self::load(|name| Ok(BUILT_IN.iter().find(|(n, _)| *n == name).map(|(_, t)| t.to_string())))
    }

    /// The templates of `dir` where it has them (`NAME.md`), else the built-in ones.
    pub fn from_dir(dir: &Path) -> Result<Self, LlmError> {
        Self::load(|name| {
            let path = dir.join(format!("{name}.md"));
            match std::fs::read_to_string(&path) {
                Ok(text) => Ok(Some(text)),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                    Ok(BUILT_IN.iter().find(|(n, _)| *n == name).map(|(_, t)| t.to_string()))
                }
                Err(e) => Err(LlmError::Io { path: path.display().to_string(), error: e.to_string() }),
            }
        })
    }

    /// Built in when `dir` is empty, else [`PromptSet::from_dir`].
    pub fn new(dir: &str) -> Result<Self, LlmError> {
        if dir.trim().is_empty() { Self::built_in() } else { Self::from_dir(Path::new(dir)) }
    }

    fn load(read: impl Fn(&str) -> Result<Option<String>, LlmError>) -> Result<Self, LlmError> {
        let mut templates = BTreeMap::new();
        for &(name, per_agent, extra) in KINDS {
            let text = read(name)?.ok_or_else(|| bad(name, "template missing".into()))?;
            let mut allowed: Vec<&str> = STATIC_VARS.to_vec();
            if per_agent {
                allowed.extend_from_slice(AGENT_VARS);
            }
            allowed.extend_from_slice(extra);
            templates.insert(name, Template::parse(name, &text, &allowed)?);
        }
        let roles = read("roles")?.ok_or_else(|| bad("roles", "template missing".into()))?;
        let strategies = parse_roles(&roles)?;
        let few_shot = FewShotSet::parse(&read("few_shot")?.unwrap_or_default())?;
        Ok(Self { templates, strategies, few_shot })
    }

    /// The template `name` (one of the `prompts/*.md` names without `.md`, except `roles`).
    pub fn get(&self, name: &str) -> Option<&Template> {
        self.templates.get(name)
    }

    /// Renders template `name` with `vars`.
    pub fn render(&self, name: &str, vars: &Vars) -> Result<String, LlmError> {
        self.get(name).ok_or_else(|| bad(name, "no such template".into()))?.render(vars)
    }

    /// Renders template `name` and gives the byte length of its part before the first
    /// placeholder not in `fixed` ([`Template::fixed_len`]).
    pub fn render_fixed(&self, name: &str, vars: &Vars, fixed: &[&str]) -> Result<(String, usize), LlmError> {
        let t = self.get(name).ok_or_else(|| bad(name, "no such template".into()))?;
        Ok((t.render(vars)?, t.fixed_len(vars, fixed)))
    }

    /// The strategy text of `role` (from `roles.md`).
    pub fn strategy(&self, role: Role) -> &str {
        &self.strategies[role.index()]
    }

    /// The few-shot examples (from `few_shot.md`).
    pub fn few_shot(&self) -> &FewShotSet {
        &self.few_shot
    }

    /// Shows `n` few-shot examples before each stage-1 / stage-2 question (`llm.few_shot`).
    pub fn set_few_shot(&mut self, n: usize) {
        self.few_shot.set_per_call(n);
    }
}

/// Splits `roles.md` into its `## Role` sections; every role needs one.
fn parse_roles(text: &str) -> Result<[String; 4], LlmError> {
    let mut out: [Option<String>; 4] = Default::default();
    let mut current: Option<usize> = None;
    for line in text.lines() {
        if let Some(head) = line.strip_prefix("## ") {
            let role = Role::ALL.iter().find(|r| r.name().eq_ignore_ascii_case(head.trim()));
            let role = role.ok_or_else(|| bad("roles", format!("unknown role heading `{}`", head.trim())))?;
            current = Some(role.index());
            out[role.index()] = Some(String::new());
        } else if let Some(k) = current {
            let s = out[k].get_or_insert_with(String::new);
            if !line.trim().is_empty() {
                if !s.is_empty() {
                    s.push(' ');
                }
                s.push_str(line.trim());
            }
        }
    }
    let mut strategies: [String; 4] = Default::default();
    for role in Role::ALL {
        match out[role.index()].take().filter(|s| !s.is_empty()) {
            Some(s) => strategies[role.index()] = s,
            None => return Err(bad("roles", format!("no `## {}` section", role.name()))),
        }
    }
    Ok(strategies)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn placeholders_render_and_braces_escape() {
        let t = Template::parse("t", "UAV {agent_id} at {position}; {{literal}}", &["agent_id", "position"])
            .unwrap();
        assert_eq!(t.placeholders().collect::<Vec<_>>(), ["agent_id", "position"]);
        let vars = Vars::from([("agent_id", "3".to_string()), ("position", "[1, 2]".to_string())]);
        assert_eq!(t.render(&vars).unwrap(), "UAV 3 at [1, 2]; {literal}");
    }

    #[test]
    fn unknown_missing_and_malformed_placeholders_fail() {
        let e = Template::parse("t", "hello {nme}", &["name"]).unwrap_err().to_string();
        assert!(e.contains("unknown placeholder `{nme}`") && e.contains("name"), "{e}");
        let t = Template::parse("t", "hello {name}", &["name"]).unwrap();
        let e = t.render(&Vars::new()).unwrap_err().to_string();
        assert!(e.contains("no value for placeholder `{name}`"), "{e}");
        assert!(Template::parse("t", "{Name}", &["Name"]).is_err());
        assert!(Template::parse("t", "open {name", &["name"]).is_err());
        assert!(Template::parse("t", "close }", &[]).is_err());
    }

    #[test]
    fn built_in_prompts_load_and_the_static_part_is_agent_free() {
        let p = PromptSet::built_in().unwrap();
        for name in ["x_task", "cot"] {
            let t = p.get(name).unwrap();
            assert!(t.placeholders().all(|v| STATIC_VARS.contains(&v)), "{name} is not static");
        }
        assert!(p.get("y_init").unwrap().placeholders().any(|v| v == "agent_id"));
        assert!(p.strategy(Role::Coordinator).contains("Commander"));
        assert!(p.strategy(Role::Decoy).contains("enemy"));
    }

    #[test]
    fn a_prompt_dir_overrides_by_name_and_is_checked() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("cot.md"), "Think about {num_agents} UAVs.").unwrap();
        let p = PromptSet::from_dir(dir.path()).unwrap();
        let vars = Vars::from([("num_agents", "4".to_string())]);
        assert_eq!(p.render("cot", &vars).unwrap(), "Think about 4 UAVs.");
        // The static part may not use per-agent values.
        std::fs::write(dir.path().join("cot.md"), "You are UAV {agent_id}.").unwrap();
        let e = PromptSet::from_dir(dir.path()).unwrap_err().to_string();
        assert!(e.contains("cot") && e.contains("{agent_id}"), "{e}");
        std::fs::write(dir.path().join("cot.md"), "ok").unwrap();
        std::fs::write(dir.path().join("roles.md"), "## Commander\nlead\n").unwrap();
        let e = PromptSet::from_dir(dir.path()).unwrap_err().to_string();
        assert!(e.contains("Coordinator"), "{e}");
    }
}
