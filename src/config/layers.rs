//! Layering: built-in defaults <- scenario <- `--config FILE`... <- `--set key=value`... <- sugar
//! flags, merged as TOML tables (later wins), with the layer that set each key remembered.
//!
//! Every layer is first deserialized alone into [`Config`] (all sections are `serde(default)`), so
//! an unknown key or a wrong type is reported against the layer that has it; the merged result is
//! then validated and range errors name the layer that set the offending key.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::Deserialize;
use toml::{Table, Value};

use super::Config;
use super::error::{ConfigError, from_toml, line_of};
use crate::check::one_line;

/// The built-in scenarios, sorted by name, embedded from `configs/scenarios/NAME.toml`.
const SCENARIOS: &[(&str, &str)] = &[
    ("cihrl", include_str!("../../configs/scenarios/cihrl.toml")),
    ("dense", include_str!("../../configs/scenarios/dense.toml")),
    ("grid2x4", include_str!("../../configs/scenarios/grid2x4.toml")),
    ("grid3x3", include_str!("../../configs/scenarios/grid3x3.toml")),
    ("grid4x2", include_str!("../../configs/scenarios/grid4x2.toml")),
    ("no-pursuer", include_str!("../../configs/scenarios/no-pursuer.toml")),
    ("scale256", include_str!("../../configs/scenarios/scale256.toml")),
];

/// Provenance name of the built-in defaults.
pub const DEFAULT_LAYER: &str = "default";

/// Names of the built-in scenarios, sorted.
pub fn scenario_names() -> Vec<&'static str> {
    SCENARIOS.iter().map(|(n, _)| *n).collect()
}

/// The TOML text of built-in scenario `name`.
pub fn scenario_text(name: &str) -> Option<&'static str> {
    SCENARIOS.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// A sugar flag (`--agents 11`) rewritten as the key it sets; it is the last, strongest layer.
#[derive(Clone, Debug, PartialEq)]
pub struct Sugar {
    /// The flag as the user typed it, e.g. `--agents`; names the layer in errors and provenance.
    pub flag: String,
    /// The dotted key it sets, e.g. `uav.count`.
    pub key: String,
    /// The value, e.g. `Integer(11)`.
    pub value: Value,
}

/// Everything the command line says about the configuration, in the order layers apply.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Layers {
    /// `--scenario`: a built-in name (see [`scenario_names`]) or a path (contains `/` or ends in `.toml`).
    pub scenario: Option<String>,
    /// `--config FILE`, in order.
    pub files: Vec<PathBuf>,
    /// `--set key.path=value`, in order (without the `--set`).
    pub sets: Vec<String>,
    /// Sugar flags, in order.
    pub sugar: Vec<Sugar>,
}

/// A resolved configuration with the layer that set each key.
#[derive(Clone, Debug, PartialEq)]
pub struct Resolved {
    /// The validated configuration.
    pub config: Config,
    /// For every dotted leaf key (arrays are leaves), the layer that set it last:
    /// `default`, `scenario NAME`, a file path, `--set key=value`, or a sugar flag.
    pub provenance: BTreeMap<String, String>,
}

/// Resolves `layers` into a validated [`Config`]; see [`resolve_traced`].
pub fn resolve(layers: &Layers) -> Result<Config, ConfigError> {
    resolve_traced(layers).map(|r| r.config)
}

/// Resolves `layers` into a validated [`Config`] plus the provenance of every key.
pub fn resolve_traced(layers: &Layers) -> Result<Resolved, ConfigError> {
    let mut merged = to_table(&Config::default());
    let mut provenance = BTreeMap::new();
    record(&merged, "", DEFAULT_LAYER, &mut provenance);
    let mut apply = |layer: &Table, name: &str| {
        merge(&mut merged, layer, "", name, &mut provenance);
    };
    if let Some(s) = &layers.scenario {
        let (table, name) = load_scenario(s)?;
        apply(&table, &name);
    }
    for path in &layers.files {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|error| ConfigError::Read { path: shown.clone(), error })?;
        apply(&parse_layer(&text, &shown)?, &shown);
    }
    for arg in &layers.sets {
        let (key, value) = parse_set(arg)?;
        let name = format!("--set {arg}");
        apply(&value_layer(&key, value, &name)?, &name);
    }
    for s in &layers.sugar {
        let key = split_key(&s.key).map_err(|reason| ConfigError::BadValue {
            layer: s.flag.clone(),
            line: None,
            key: s.key.clone(),
            message: reason.to_string(),
        })?;
        apply(&value_layer(&key, s.value.clone(), &s.flag)?, &s.flag);
    }
    let config =
        Config::deserialize(Value::Table(merged)).map_err(|e| from_toml(&e, "merged config", None))?;
    if let Err(mut e) = config.validate() {
        if let ConfigError::Invalid { key, from, .. } = &mut e {
            *from = provenance.get(key.as_str()).cloned();
        }
        return Err(e);
    }
    Ok(Resolved { config, provenance })
}

/// Loads the scenario layer: its table and its provenance name.
fn load_scenario(s: &str) -> Result<(Table, String), ConfigError> {
    if s.contains('/') || s.ends_with(".toml") {
        let text =
            std::fs::read_to_string(s).map_err(|error| ConfigError::Read { path: s.to_string(), error })?;
        return Ok((parse_layer(&text, s)?, format!("scenario {s}")));
    }
    let text = scenario_text(s)
        .ok_or_else(|| ConfigError::UnknownScenario { name: s.to_string(), known: scenario_names() })?;
    Ok((parse_layer(text, &format!("configs/scenarios/{s}.toml"))?, format!("scenario {s}")))
}

/// Parses one file layer and checks it alone against [`Config`].
pub(crate) fn parse_layer(text: &str, layer: &str) -> Result<Table, ConfigError> {
    let table = text.parse::<Table>().map_err(|e| ConfigError::Syntax {
        layer: layer.to_string(),
        line: e.span().map(|s| line_of(text, s.start)),
        message: one_line(e.message()),
    })?;
    toml::from_str::<Config>(text).map_err(|e| from_toml(&e, layer, Some(text)))?;
    Ok(table)
}

/// Splits `a.b.c` into its segments; no segment may be empty.
fn split_key(key: &str) -> Result<Vec<String>, &'static str> {
    let key = key.trim();
    if key.is_empty() {
        return Err("empty key");
    }
    let parts: Vec<String> = key.split('.').map(|p| p.trim().to_string()).collect();
    if parts.iter().any(String::is_empty) {
        return Err("empty segment in key");
    }
    Ok(parts)
}

/// Splits a `--set key.path=value` argument. The value is parsed as a TOML value (`11`, `0.5`,
/// `true`, `[1, 2]`, `"greedy"`); anything that does not parse is taken as a bare string
/// (`none`). Whitespace around the key and the value is ignored.
pub fn parse_set(arg: &str) -> Result<(Vec<String>, Value), ConfigError> {
    let bad = |reason: &str| ConfigError::BadSet { arg: arg.to_string(), reason: reason.to_string() };
    let (key, raw) = arg.split_once('=').ok_or_else(|| bad("expected key.path=value"))?;
    let key = split_key(key).map_err(bad)?;
    let raw = raw.trim();
    let value = raw.parse::<Value>().unwrap_or_else(|_| Value::String(raw.to_string()));
    Ok((key, value))
}

/// A layer holding one value at `key`, checked alone against [`Config`].
fn value_layer(key: &[String], value: Value, layer: &str) -> Result<Table, ConfigError> {
    let mut nested = value;
    for part in key.iter().rev() {
        let mut t = Table::new();
        t.insert(part.clone(), nested);
        nested = Value::Table(t);
    }
    let table = match nested {
        Value::Table(t) => t,
        _ => Table::new(),
    };
    Config::deserialize(Value::Table(table.clone())).map_err(|e| from_toml(&e, layer, None))?;
    Ok(table)
}

/// `Config` as a TOML table.
pub(crate) fn to_table(config: &Config) -> Table {
    match Value::try_from(config) {
        Ok(Value::Table(t)) => t,
        _ => Table::new(),
    }
}

/// `prefix.key`, or `key` at the root.
fn join(prefix: &str, key: &str) -> String {
    if prefix.is_empty() { key.to_string() } else { format!("{prefix}.{key}") }
}

/// Marks every leaf under `table` as set by `layer`.
fn record(table: &Table, prefix: &str, layer: &str, provenance: &mut BTreeMap<String, String>) {
    for (k, v) in table {
        let path = join(prefix, k);
        match v {
            Value::Table(t) => record(t, &path, layer, provenance),
            _ => {
                provenance.insert(path, layer.to_string());
            }
        }
    }
}

/// Deep merge: tables merge key-wise, anything else replaces; provenance follows.
fn merge(
    base: &mut Table,
    layer: &Table,
    prefix: &str,
    name: &str,
    provenance: &mut BTreeMap<String, String>,
) {
    for (k, v) in layer {
        let path = join(prefix, k);
        match (base.get_mut(k), v) {
            (Some(Value::Table(b)), Value::Table(l)) => merge(b, l, &path, name, provenance),
            _ => {
                // Whatever was under this key before is gone.
                let below = format!("{path}.");
                provenance.retain(|key, _| *key != path && !key.starts_with(&below));
                match v {
                    Value::Table(t) => record(t, &path, name, provenance),
                    _ => {
                        provenance.insert(path, name.to_string());
                    }
                }
                base.insert(k.clone(), v.clone());
            }
        }
    }
}
