//! Sharded evaluation for batch schedulers: `rally eval --shard K/N` jobs merged by `rally merge`
//! give byte-for-byte the unsharded run's results.json; gaps, overlaps and foreign runs are
//! one-line errors.

use crate::support::{ok, rally};
use std::fs;
use std::path::Path;

/// 5 episodes of 60 steps, seed 3: small, but enough to split unevenly.
const RUN: &[&str] = &["eval", "--quiet", "--episodes", "5", "--seed", "3", "--set", "episode.steps=60"];

fn eval(dir: &Path, out: &str, extra: &[&str]) {
    let mut args = RUN.to_vec();
    args.extend_from_slice(&["--out", out]);
    args.extend_from_slice(extra);
    ok(dir, &args);
}

fn one_line_error(dir: &Path, args: &[&str]) -> String {
    let out = rally(dir, args);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "rally {args:?}: {stderr}");
    assert!(stderr.lines().count() == 1 && stderr.starts_with("rally: "), "{stderr}");
    stderr
}

#[test]
fn two_shards_merged_equal_the_unsharded_run_byte_for_byte() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    eval(d, "whole", &[]);
    eval(d, "s0", &["--shard", "0/2", "--jobs", "1"]);
    eval(d, "s1", &["--shard", "1/2", "--jobs", "2"]);
    let s0: serde_json::Value =
        serde_json::from_slice(&fs::read(d.join("s0/results.json")).unwrap()).unwrap();
    let seeds: Vec<u64> =
        s0["episodes"].as_array().unwrap().iter().map(|e| e["seed"].as_u64().unwrap()).collect();
    assert_eq!(seeds, vec![3, 5, 7], "shard 0/2 runs episodes 0, 2, 4 with their seeds");
    // Shards in any order.
    let table = ok(d, &["merge", "s1", "s0", "--out", "merged"]);
    assert!(table.contains("episodes 5") && table.contains("run merged"), "{table}");
    let whole = fs::read(d.join("whole/results.json")).unwrap();
    let merged = fs::read(d.join("merged/results.json")).unwrap();
    assert!(whole == merged, "merged results.json differs from the unsharded run's");
    assert_eq!(fs::read(d.join("merged/config.toml")).unwrap(), fs::read(d.join("s1/config.toml")).unwrap());
    // --format json prints the same bytes.
    let json = ok(d, &["merge", "s0", "s1", "--out", "merged2", "--format", "json"]);
    assert!(json.as_bytes() == whole.as_slice());
}

#[test]
fn merge_names_a_missing_shard_a_duplicate_and_another_run() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    eval(d, "a0", &["--shard", "0/3"]);
    eval(d, "a1", &["--shard", "1/3"]);
    eval(d, "other", &["--shard", "2/3", "--agents", "3"]);
    let missing = one_line_error(d, &["merge", "a0", "a1", "--out", "m"]);
    assert!(missing.contains("episode 2 of 5"), "{missing}");
    let dup = one_line_error(d, &["merge", "a0", "a1", "a0", "--out", "m"]);
    assert!(dup.contains("more than one shard"), "{dup}");
    let foreign = one_line_error(d, &["merge", "a0", "a1", "other", "--out", "m"]);
    assert!(foreign.contains("other") && foreign.contains("configuration"), "{foreign}");
    let absent = one_line_error(d, &["merge", "a0", "nope", "--out", "m"]);
    assert!(absent.contains("nope"), "{absent}");
    assert!(!d.join("m").exists(), "a failed merge left a run directory");
}

#[test]
fn bad_shard_specs_are_one_line_errors() {
    let tmp = tempfile::tempdir().unwrap();
    for spec in ["2/2", "0/0", "a/b", "1"] {
        let err = one_line_error(tmp.path(), &["eval", "--shard", spec]);
        assert!(err.contains("--shard") || err.contains("K/N"), "{spec}: {err}");
    }
    let err = one_line_error(tmp.path(), &["eval", "--episodes", "2", "--shard", "2/3"]);
    assert!(err.contains("owns no episode"), "{err}");
    assert!(!tmp.path().join("runs").exists(), "a failed run left a run directory");
}
