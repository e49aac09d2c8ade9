//! The documentation against the repository and the binary (issue 34): every relative link in
//! README.md and docs/*.md points at a file that exists (and at a heading of it, for `#anchor`
//! links), and every `rally ...` command line they show (in sh code blocks and in inline code)
//! parses: its subcommand and flags are ones the binary knows.

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};

use clap::Parser;
use clap::error::ErrorKind;
use rally::cli::Cli;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// README.md and the pages under docs/ (research notes included).
fn pages() -> Vec<PathBuf> {
    let mut v = vec![root().join("README.md")];
    let mut dirs = vec![root().join("docs")];
    while let Some(d) = dirs.pop() {
        for e in fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                dirs.push(p);
            } else if p.extension().is_some_and(|x| x == "md") {
                v.push(p);
            }
        }
    }
    v.sort();
    v
}

/// GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens.
fn slug(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric() || *c == ' ' || *c == '-' || *c == '_')
        .map(|c| if c == ' ' { '-' } else { c })
        .collect()
}

/// The anchors of a Markdown file's headings (outside code blocks), with GitHub's `-1`, `-2`
/// suffixes for repeats.
fn anchors(text: &str) -> BTreeSet<String> {
    let mut seen = BTreeSet::new();
    let mut fenced = false;
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if fenced || !line.starts_with('#') {
            continue;
        }
        let heading = line.trim_start_matches('#');
        if !heading.starts_with(' ') {
            continue;
        }
        let base = slug(heading);
        let mut a = base.clone();
        let mut k = 0;
        while seen.contains(&a) {
            k += 1;
            a = format!("{base}-{k}");
        }
        seen.insert(a);
    }
    seen
}

/// The targets of the Markdown links `[text](target)` of `text` (outside code).
fn links(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut fenced = false;
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if fenced {
            continue;
        }
        let mut rest = line;
        while let Some(k) = rest.find("](") {
            let after = &rest[k + 2..];
            let Some(end) = after.find(')') else { break };
            out.push(after[..end].to_string());
            rest = &after[end..];
        }
    }
    out
}

#[test]
fn every_relative_link_in_the_readme_and_docs_resolves() {
    let mut broken = Vec::new();
    let mut checked = 0;
    for page in pages() {
        let text = fs::read_to_string(&page).unwrap();
        for target in links(&text) {
            if target.contains("://") || target.starts_with("mailto:") {
                continue;
            }
            checked += 1;
            let (file, anchor) =
                target.split_once('#').map_or((target.as_str(), None), |(f, a)| (f, Some(a)));
            let path = if file.is_empty() { page.clone() } else { page.parent().unwrap().join(file) };
            let name = page.strip_prefix(root()).unwrap().display().to_string();
            if !path.exists() {
                broken.push(format!("{name}: {target} (no such file)"));
                continue;
            }
            if let Some(a) = anchor
                && path.extension().is_some_and(|x| x == "md")
                && !anchors(&fs::read_to_string(&path).unwrap()).contains(a)
            {
                broken.push(format!("{name}: {target} (no such heading)"));
            }
        }
    }
    assert!(broken.is_empty(), "{} broken links:\n{}", broken.len(), broken.join("\n"));
    assert!(checked >= 30, "only {checked} relative links found: is the parser right?");
}

/// Splits a command line as a shell would (quotes, no expansion).
fn words(line: &str) -> Vec<String> {
    let (mut out, mut cur, mut quote, mut any) = (Vec::new(), String::new(), None, false);
    for c in line.chars() {
        match (quote, c) {
            (None, '\'' | '"') => (quote, any) = (Some(c), true),
            (Some(q), c) if c == q => quote = None,
            (None, c) if c.is_whitespace() => {
                if any {
                    out.push(std::mem::take(&mut cur));
                    any = false;
                }
            }
            (_, c) => {
                cur.push(c);
                any = true;
            }
        }
    }
    if any {
        out.push(cur);
    }
    out
}

/// The `rally` command of a shell line, if it is one: leading `VAR=value` words dropped, cut at a
/// pipe, redirection, `&&`, `;` or comment; `cargo run --release --` counts as `rally`.
fn rally_command(line: &str) -> Option<Vec<String>> {
    let mut line = line.trim();
    for stop in [" | ", " > ", " >> ", " 2>", " && ", " ; ", " # ", " &"] {
        if let Some(k) = line.find(stop) {
            line = &line[..k];
        }
    }
    let mut w = words(line);
    while w.first().is_some_and(|x| x.contains('=') && !x.starts_with('-')) {
        w.remove(0);
    }
    if w.len() >= 4 && w[..4] == ["cargo", "run", "--release", "--"] {
        w.drain(..3);
        w[0] = "rally".into();
    }
    // `[--flag VALUE]`: an optional flag in a usage line; `...`: more of the same.
    let w: Vec<String> = w
        .into_iter()
        .map(|x| x.trim_matches(['[', ']']).to_string())
        .filter(|x| !x.is_empty() && x != "...")
        .collect();
    (w.first().map(String::as_str) == Some("rally")).then_some(w)
}

/// Every `rally` command line of `text`: in sh / bash / untyped code blocks (continued lines
/// joined) and in inline code.
fn commands(text: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let mut block: Option<bool> = None;
    let mut pending = String::new();
    for line in text.lines() {
        let t = line.trim_start();
        if let Some(lang) = t.strip_prefix("```") {
            block = match block {
                Some(_) => None,
                None => Some(matches!(lang.trim(), "" | "sh" | "bash" | "shell" | "console")),
            };
            continue;
        }
        match block {
            Some(true) => {
                let l = t.strip_prefix("$ ").unwrap_or(t);
                if let Some(head) = l.strip_suffix('\\') {
                    pending.push_str(head);
                    pending.push(' ');
                    continue;
                }
                pending.push_str(l);
                out.extend(rally_command(&std::mem::take(&mut pending)));
            }
            Some(false) => {}
            None => {
                let parts: Vec<&str> = line.split('`').collect();
                for code in parts.iter().skip(1).step_by(2) {
                    out.extend(rally_command(code));
                }
            }
        }
    }
    out
}

#[test]
fn every_rally_command_in_the_readme_and_docs_parses() {
    let mut bad = Vec::new();
    let mut checked = 0;
    for page in pages() {
        let text = fs::read_to_string(&page).unwrap();
        let name = page.strip_prefix(root()).unwrap().display().to_string();
        for cmd in commands(&text) {
            checked += 1;
            // A placeholder for any subcommand.
            if cmd.get(1).is_some_and(|s| s == "SUBCOMMAND") {
                continue;
            }
            if let Err(e) = Cli::try_parse_from(&cmd) {
                // Only names the binary does not know; a value that is a placeholder
                // (`--agents N`) or a missing argument is the reader's to fill.
                if matches!(e.kind(), ErrorKind::UnknownArgument | ErrorKind::InvalidSubcommand) {
                    let why = e.to_string().lines().next().unwrap_or_default().to_string();
                    bad.push(format!("{name}: {}: {why}", cmd.join(" ")));
                }
            }
        }
    }
    assert!(bad.is_empty(), "{} commands the binary does not take:\n{}", bad.len(), bad.join("\n"));
    assert!(checked >= 50, "only {checked} rally commands found: is the parser right?");
}

#[test]
fn the_parsers_of_this_test_read_what_they_should() {
    assert_eq!(slug("CIHRL's own setting and table"), "cihrls-own-setting-and-table");
    assert_eq!(
        slug("The distillation loop on this machine (SmolLM2-135M)"),
        "the-distillation-loop-on-this-machine-smollm2-135m"
    );
    assert_eq!(slug("Python: PettingZoo, VecEnv and Ray RLlib"), "python-pettingzoo-vecenv-and-ray-rllib");
    let a = anchors("# A\n## B\n```\n# not a heading\n```\n## B\n");
    assert_eq!(a.into_iter().collect::<Vec<_>>(), ["a", "b", "b-1"]);
    assert_eq!(links("see [x](docs/a.md#b) and [y](#c)\n```\n[z](no)\n```"), ["docs/a.md#b", "#c"]);
    let c = commands(
        "```sh\nRAYON_NUM_THREADS=1 rally eval \\\n  --agents 3 | tail -1\n```\nand `rally replay FILE...`, `--x`",
    );
    assert_eq!(c, [vec!["rally", "eval", "--agents", "3"], vec!["rally", "replay", "FILE..."]]);
    assert_eq!(words(r#"rally eval --set 'a="b c"' --x"#), ["rally", "eval", "--set", r#"a="b c""#, "--x"]);
    assert!(Path::new(&root()).join("docs/running.md").is_file());
}
