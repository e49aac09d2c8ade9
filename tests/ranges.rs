//! Every numeric key's documented range (issue 37): configs/default.toml gives each one a
//! `# Range: INTERVAL UNIT` line, and the code must hold to it. The keys come from
//! `Config::default()`, so a new key without a documented range fails here. For every finite,
//! numeric end of an interval a value just outside is refused with an error naming the key and a
//! closed end is accepted (unless the line names a rule that ties the key to others: text after
//! `;`, or an end that is another key); the default lies inside; `inf` ends still refuse infinity.

use rally::config::{Config, DEFAULT_TOML, Layers, resolve};

/// A numeric key with the text of its `# Range:` line.
struct Documented {
    key: String,
    integer: bool,
    /// The default, as a TOML value (a list for list keys).
    default: toml::Value,
    line: String,
}

/// One end of an interval: a number (`inf` included) or another key's expression.
#[derive(Debug, PartialEq)]
enum End {
    /// The value and its spelling in the line.
    Number(f64, String),
    Expr(String),
}

/// `[lo, hi)` and its kin, with whether each end is closed.
#[derive(Debug)]
struct Interval {
    lo: End,
    lo_closed: bool,
    hi: End,
    hi_closed: bool,
}

fn end(text: &str) -> End {
    match text.trim() {
        "inf" => End::Number(f64::INFINITY, "inf".into()),
        "-inf" => End::Number(f64::NEG_INFINITY, "-inf".into()),
        t => t.parse::<f64>().map(|x| End::Number(x, t.into())).unwrap_or_else(|_| End::Expr(t.into())),
    }
}

/// The interval at the start of a range line (after an optional `each in `), or why not.
fn interval(line: &str) -> Result<Interval, String> {
    let text = line.strip_prefix("each in ").unwrap_or(line);
    let lo_closed = match text.chars().next() {
        Some('[') => true,
        Some('(') => false,
        _ => return Err(format!("no interval at the start of {line:?}")),
    };
    let close = text.find([']', ')']).ok_or_else(|| format!("unclosed interval in {line:?}"))?;
    let (lo, hi) = text[1..close].split_once(", ").ok_or_else(|| format!("no `lo, hi` in {line:?}"))?;
    let unit = text[close + 1..].trim();
    if unit.is_empty() || unit.starts_with(';') {
        return Err(format!("no unit after the interval in {line:?}"));
    }
    Ok(Interval { lo: end(lo), lo_closed, hi: end(hi), hi_closed: text[close..].starts_with(']') })
}

/// Every numeric leaf of the defaults with the range line above it in default.toml.
fn documented() -> (Vec<Documented>, Vec<String>) {
    let mut ranges = std::collections::BTreeMap::new();
    let (mut section, mut pending) = (String::new(), None);
    for line in DEFAULT_TOML.lines() {
        if let Some(s) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            section = s.to_string();
        } else if let Some(r) = line.strip_prefix("# Range: ") {
            pending = Some(r.to_string());
        } else if let Some((k, _)) = line.split_once(" = ").filter(|_| !line.starts_with('#')) {
            let key = if section.is_empty() { k.to_string() } else { format!("{section}.{k}") };
            if let Some(r) = pending.take() {
                ranges.insert(key, r);
            }
        }
    }
    let toml::Value::Table(table) = toml::Value::try_from(Config::default()).unwrap() else { unreachable!() };
    let (mut found, mut missing) = (Vec::new(), Vec::new());
    walk(&table, "", &mut |key, integer, default| match ranges.get(key) {
        Some(line) => {
            found.push(Documented { key: key.into(), integer, default: default.clone(), line: line.clone() })
        }
        None => missing.push(key.to_string()),
    });
    (found, missing)
}

fn walk(t: &toml::Table, prefix: &str, f: &mut dyn FnMut(&str, bool, &toml::Value)) {
    for (k, v) in t {
        let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        match v {
            toml::Value::Integer(_) => f(&key, true, v),
            toml::Value::Float(_) => f(&key, false, v),
            toml::Value::Table(sub) => walk(sub, &key, f),
            toml::Value::Array(a) if a.first().is_some_and(|x| x.is_integer() || x.is_float()) => {
                f(&key, a[0].is_integer(), v)
            }
            _ => {}
        }
    }
}

/// The TOML text that sets `d`'s key to `x` (a list keeps its other elements).
fn spelled(d: &Documented, x: f64) -> String {
    written(d, if d.integer { format!("{}", x as i128) } else { format!("{x:?}") })
}

/// The TOML text that sets `d`'s key to the number `one` (a list keeps its other elements).
fn written(d: &Documented, one: String) -> String {
    match &d.default {
        toml::Value::Array(a) => {
            let rest: Vec<String> = a[1..].iter().map(|v| v.to_string()).collect();
            format!("[{}]", std::iter::once(one).chain(rest).collect::<Vec<_>>().join(", "))
        }
        _ => one,
    }
}

/// What `rally` says of `key = value`: `Ok` or the error's text.
fn outcome(key: &str, value: &str) -> Result<(), String> {
    let layers = Layers { sets: vec![format!("{key}={value}")], ..Layers::default() };
    resolve(&layers).map(|_| ()).map_err(|e| e.to_string())
}

/// The value just beyond a finite end, outward, or `None` for an end TOML cannot go past.
fn beyond(x: f64, up: bool, integer: bool) -> Option<f64> {
    let step = if integer { 1.0 } else { (x.abs() * 1e-6).max(1e-9) };
    let y = if up { x + step } else { x - step };
    (!integer || y.abs() <= 9.2e18).then_some(y)
}

/// The problems with one documented key.
fn problems(d: &Documented) -> Vec<String> {
    let iv = match interval(&d.line) {
        Ok(iv) => iv,
        Err(why) => return vec![format!("{}: {why}", d.key)],
    };
    let ties = d.line.contains(';');
    let mut out = Vec::new();
    let first = match &d.default {
        toml::Value::Array(a) => a[0].as_float().or(a[0].as_integer().map(|i| i as f64)),
        v => v.as_float().or(v.as_integer().map(|i| i as f64)),
    }
    .unwrap();
    let inside = |x: f64| {
        let above = match iv.lo {
            End::Number(lo, _) => x > lo || (iv.lo_closed && x == lo),
            End::Expr(_) => true,
        };
        let below = match iv.hi {
            End::Number(hi, _) => x < hi || (iv.hi_closed && x == hi),
            End::Expr(_) => true,
        };
        above && below
    };
    if !inside(first) {
        out.push(format!("{}: the default {first} is outside {}", d.key, d.line));
    }
    for (e, closed, up) in [(&iv.lo, iv.lo_closed, false), (&iv.hi, iv.hi_closed, true)] {
        let End::Number(x, text) = e else { continue };
        let x = *x;
        if x.is_infinite() {
            if !d.integer && outcome(&d.key, &spelled(d, x)).is_ok() {
                out.push(format!("{}: {x} is accepted, but the range is {}", d.key, d.line));
            }
            continue;
        }
        let outside = if closed { beyond(x, up, d.integer) } else { Some(x) };
        if let Some(y) = outside {
            match outcome(&d.key, &spelled(d, y)) {
                Ok(()) => out.push(format!("{}: {y} is accepted, but the range is {}", d.key, d.line)),
                Err(e) if !e.contains(&d.key) => {
                    out.push(format!("{}: {y} is refused naming another key: {e}", d.key))
                }
                Err(_) => {}
            }
        }
        if closed && !ties {
            // The end as the line spells it (an i64 end is not exact as f64).
            let at = if d.integer { text.clone() } else { format!("{x:?}") };
            if let Err(e) = outcome(&d.key, &written(d, at)) {
                out.push(format!("{}: the end {x} of {} is refused: {e}", d.key, d.line));
            }
        }
    }
    out
}

#[test]
fn the_range_parser_reads_ends_units_and_ties() {
    let iv = interval("[0, mpc_thr_hover) (normalised thrust)").unwrap();
    assert_eq!((iv.lo, iv.lo_closed), (End::Number(0.0, "0".into()), true));
    assert_eq!((iv.hi, iv.hi_closed), (End::Expr("mpc_thr_hover".into()), false));
    let iv = interval("each in (0, inf) kg m^2").unwrap();
    assert_eq!((iv.lo_closed, iv.hi), (false, End::Number(f64::INFINITY, "inf".into())));
    assert!(interval("(0, inf)").is_err(), "a range without a unit");
    assert!(interval("finite and > 0 m").is_err());
    assert_eq!(beyond(1.0, false, true), Some(0.0));
    assert_eq!(beyond(0.0, false, false), Some(-1e-9));
}

#[test]
fn every_numeric_key_documents_a_range_with_its_unit_and_the_code_holds_to_it() {
    let (keys, missing) = documented();
    assert!(missing.is_empty(), "numeric keys without a `# Range:` line in default.toml: {missing:?}");
    assert!(keys.len() > 200, "only {} numeric keys", keys.len());
    let found: Vec<String> = keys.iter().flat_map(problems).collect();
    assert!(found.is_empty(), "{} problems:\n{}", found.len(), found.join("\n"));
}
