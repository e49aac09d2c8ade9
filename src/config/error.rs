//! [`ConfigError`], the one error type of configuration loading, and its translation from toml's
//! deserialization errors (span -> line, toml's key trail -> dotted key).
//!
//! Every variant displays as one line starting with `config error: `, naming the layer (file and
//! line, or the whole `--set` argument), the dotted key and, for range errors, the allowed range.

use std::fmt::Write as _;

use crate::check::one_line;

/// Why a configuration could not be loaded or is not acceptable.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// A config or scenario file could not be read.
    #[error("config error: cannot read {path}: {error}")]
    Read {
        /// The path as given.
        path: String,
        /// The I/O error (not exposed as `source`, so a `{:#}` chain does not repeat it).
        error: std::io::Error,
    },
    /// A file is not valid TOML.
    #[error("config error: {}: invalid TOML: {message}", at(.layer, .line))]
    Syntax {
        /// The layer (a file path).
        layer: String,
        /// 1-based line of the error, when toml reported a position.
        line: Option<usize>,
        /// toml's description.
        message: String,
    },
    /// A layer names a key that does not exist.
    #[error("config error: {}: unknown key `{key}` (expected one of: {})", at(.layer, .line), .expected.join(", "))]
    UnknownKey {
        /// The layer: a file path, `--set key=value`, a sugar flag.
        layer: String,
        /// 1-based line, for files.
        line: Option<usize>,
        /// The full dotted key, e.g. `uav.cout`.
        key: String,
        /// The keys allowed at that place.
        expected: Vec<String>,
    },
    /// A layer gives a key a value of the wrong type (or an unknown variant).
    #[error("config error: {}: bad value for `{key}`: {message}", at(.layer, .line))]
    BadValue {
        /// The layer: a file path, `--set key=value`, a sugar flag.
        layer: String,
        /// 1-based line, for files.
        line: Option<usize>,
        /// The full dotted key (empty when toml did not say).
        key: String,
        /// toml's description, e.g. `invalid type: string "abc", expected usize`.
        message: String,
    },
    /// A `--set` argument is malformed (no `=`, empty key or key segment).
    #[error("config error: --set {arg}: {reason}")]
    BadSet {
        /// The argument as given (without `--set`).
        arg: String,
        /// What is wrong with it.
        reason: String,
    },
    /// `--scenario NAME` names no built-in scenario (and is not a path).
    #[error("config error: unknown scenario `{name}` (known: {}; or give a path to a .toml file)", .known.join(", "))]
    UnknownScenario {
        /// The name as given.
        name: String,
        /// The built-in scenario names, sorted.
        known: Vec<&'static str>,
    },
    /// A resolved value is outside its allowed range.
    #[error("config error: {key} = {value}{} must be {rule}", from_suffix(.from))]
    Invalid {
        /// The dotted key.
        key: String,
        /// The offending value, as TOML-ish text.
        value: String,
        /// The rule, naming the allowed range, e.g. `in [1, 4096]`.
        rule: String,
        /// The layer that set the key last (filled in by [`crate::config::resolve`]).
        from: Option<String>,
    },
}

impl ConfigError {
    /// The dotted key the error is about, when there is one.
    pub fn key(&self) -> Option<&str> {
        match self {
            ConfigError::UnknownKey { key, .. }
            | ConfigError::BadValue { key, .. }
            | ConfigError::Invalid { key, .. } => Some(key),
            _ => None,
        }
    }
}

/// `layer:line` or `layer`.
fn at(layer: &str, line: &Option<usize>) -> String {
    match line {
        Some(l) => format!("{layer}:{l}"),
        None => layer.to_string(),
    }
}

/// ` (from LAYER)` or nothing.
fn from_suffix(from: &Option<String>) -> String {
    from.as_ref().map(|f| format!(" (from {f})")).unwrap_or_default()
}

/// 1-based line of byte offset `pos` in `text`.
pub(crate) fn line_of(text: &str, pos: usize) -> usize {
    let end = pos.min(text.len());
    text.as_bytes()[..end].iter().filter(|&&b| b == b'\n').count() + 1
}

/// The backtick-quoted words of `s`, in order.
fn quoted(s: &str) -> Vec<String> {
    s.split('`').skip(1).step_by(2).map(str::to_string).collect()
}

/// The dotted key trail toml keeps inside its error; it only shows it when the error has no
/// input attached (then its `Display` ends with a line "in `a.b`").
fn key_trail(err: &toml::de::Error) -> Vec<String> {
    let mut e = err.clone();
    e.set_input(None);
    let shown = e.to_string();
    shown
        .lines()
        .rev()
        .find_map(|l| l.strip_prefix("in `").and_then(|r| r.strip_suffix('`')))
        .map(|k| k.split('.').map(str::to_string).collect())
        .unwrap_or_default()
}

/// Translates toml's deserialization error on `layer` (whose text is `text`, for files) into a
/// [`ConfigError`] naming the line and the full dotted key.
pub(crate) fn from_toml(err: &toml::de::Error, layer: &str, text: Option<&str>) -> ConfigError {
    let line = match (text, err.span()) {
        (Some(t), Some(span)) => Some(line_of(t, span.start)),
        _ => None,
    };
    let message = one_line(err.message());
    let mut path = key_trail(err);
    if let Some(rest) = message.strip_prefix("unknown field ") {
        // "unknown field `cout`, expected one of `count`, `radius`" / "..., there are no fields".
        let (field, expected) = rest.split_once(", ").unwrap_or((rest, ""));
        path.extend(quoted(field));
        return ConfigError::UnknownKey {
            layer: layer.to_string(),
            line,
            key: path.join("."),
            expected: quoted(expected),
        };
    }
    ConfigError::BadValue { layer: layer.to_string(), line, key: path.join("."), message }
}

/// Renders a float list as `[a, b, c]` for error messages.
pub(crate) fn list(xs: &[f64]) -> String {
    let mut s = String::from("[");
    for (i, x) in xs.iter().enumerate() {
        if i > 0 {
            s.push_str(", ");
        }
        let _ = write!(s, "{x}");
    }
    s.push(']');
    s
}
