//! Every numeric key against adversarial values (issue 37): the keys are read from what `rally
//! config` prints, so a new key is covered by construction. Each value goes into one short eval
//! (one episode of 60 steps, so one decision round and the scene's layout, the sensors and the
//! safety filter all run) and must end in exit 0, or in exit 2 with one `rally:` line; never a
//! panic, an abort, a signal or a hang (each run is killed after [`LIMIT`]).

use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use crate::support::{ok, run_limited};

/// A run that takes longer hangs (a 60-step episode takes well under a second).
const LIMIT: Duration = Duration::from_secs(20);

/// Values for a float key (TOML spellings).
const FLOATS: [&str; 8] = ["nan", "inf", "-inf", "1e308", "-1e308", "0.0", "-1.0", "1e9"];
/// Values for an integer key: TOML has no NaN or infinity for integers (those are type errors,
/// and they are tried too, once per key, through `nan`).
const INTS: [&str; 6] = ["0", "-1", "1000000000", "9223372036854775807", "-9223372036854775808", "nan"];

/// Every numeric leaf of the config `rally config` prints, as (dotted key, is an integer); a
/// list of numbers is one key (set to a one-element list).
fn numeric_keys(table: &toml::Table, prefix: &str, out: &mut Vec<(String, bool)>) {
    for (k, v) in table {
        let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        match v {
            toml::Value::Integer(_) => out.push((key, true)),
            toml::Value::Float(_) => out.push((key, false)),
            toml::Value::Table(t) => numeric_keys(t, &key, out),
            toml::Value::Array(a) if a.first().is_some_and(|x| x.is_float() || x.is_integer()) => {
                out.push((key, a[0].is_integer()))
            }
            _ => {}
        }
    }
}

/// What went wrong with `rally eval ... --set KEY=VALUE`, if anything: `Err(why)`, else
/// `Ok(true)` when the run succeeded and `Ok(false)` when it was refused in one line.
fn try_value(dir: &Path, key: &str, value: &str, list: bool, run: usize) -> Result<bool, String> {
    let set = if list { format!("{key}=[{value}]") } else { format!("{key}={value}") };
    let out = format!("run-{run}");
    // The base keys first: the key under test comes last and wins when it is one of them.
    let args = [
        "eval",
        "--quiet",
        "--force",
        "--out",
        &out,
        "--set",
        "eval.episodes=1",
        "--set",
        "episode.steps=60",
        "--set",
        "eval.jobs=1",
        "--set",
        &set,
    ];
    let (code, stderr) = run_limited(dir, &args, LIMIT).map_err(|e| format!("{set}: {e}"))?;
    let lines: Vec<&str> = stderr.trim().lines().collect();
    let _ = std::fs::remove_dir_all(dir.join(&out));
    match code {
        Some(0) => Ok(true),
        Some(2) if lines.len() == 1 && lines[0].starts_with("rally: ") => Ok(false),
        Some(2) => Err(format!("{set}: exit 2 but not one `rally:` line: {stderr:?}")),
        code => Err(format!("{set}: exit {code:?} (signal or panic): {}", stderr.trim())),
    }
}

#[test]
fn every_numeric_key_ends_in_success_or_one_line_for_any_value() {
    let tmp = tempfile::tempdir().unwrap();
    let printed: toml::Table = toml::from_str(&ok(tmp.path(), &["config"])).expect("rally config is TOML");
    let mut keys = Vec::new();
    numeric_keys(&printed, "", &mut keys);
    assert!(keys.len() > 100, "only {} numeric keys found", keys.len());
    for k in ["arena.half_width", "pursuer.radius", "uav.spawn_gap", "episode.steps", "seed"] {
        assert!(keys.iter().any(|(key, _)| key == k), "{k} is not walked");
    }
    let list_keys: Vec<bool> = keys
        .iter()
        .map(|(k, _)| {
            let mut t = &printed;
            let parts: Vec<&str> = k.split('.').collect();
            for p in &parts[..parts.len() - 1] {
                t = t[*p].as_table().unwrap();
            }
            t[parts[parts.len() - 1]].is_array()
        })
        .collect();
    let cases: Vec<(usize, &str)> = keys
        .iter()
        .enumerate()
        .flat_map(|(i, (_, int))| (if *int { &INTS[..] } else { &FLOATS[..] }).iter().map(move |v| (i, *v)))
        .collect();
    // The base run itself succeeds, so a refusal is the value's doing.
    assert_eq!(try_value(tmp.path(), "seed", "1", false, usize::MAX), Ok(true), "the base run fails");
    let next = Mutex::new(0usize);
    let failures = Mutex::new(Vec::new());
    let accepted = AtomicUsize::new(0);
    let workers = std::thread::available_parallelism().map_or(2, |n| n.get()).min(4);
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| {
                loop {
                    let c = {
                        let mut n = next.lock().unwrap();
                        *n += 1;
                        *n - 1
                    };
                    let Some(&(i, value)) = cases.get(c) else { break };
                    match try_value(tmp.path(), &keys[i].0, value, list_keys[i], c) {
                        Ok(true) => {
                            accepted.fetch_add(1, Ordering::Relaxed);
                        }
                        Ok(false) => {}
                        Err(f) => failures.lock().unwrap().push(f),
                    }
                }
            });
        }
    });
    let mut failures = failures.into_inner().unwrap();
    failures.sort();
    let accepted = accepted.into_inner();
    eprintln!("{} cases over {} keys: {accepted} ran, the rest refused in one line", cases.len(), keys.len());
    // 0 (or 1e9) is a legal value of many keys: a walk that refuses nearly everything tests nothing.
    assert!(accepted * 10 >= cases.len(), "only {accepted} of {} cases ran an episode", cases.len());
    assert!(
        failures.is_empty(),
        "{} of {} cases ({} keys) failed:\n{}",
        failures.len(),
        cases.len(),
        keys.len(),
        failures.join("\n")
    );
}
