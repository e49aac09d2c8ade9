//! The offline teacher (`llm.rules_reasoning`): the rules backend's chain of thought changes no
//! decision (the same episodes, bit for bit, as the plain rules backend), and `rally
//! collect-gpt --llm rules` with no network yields samples that `rally export-sft` keeps: prompts
//! recorded, replies that read to the same answer sentence and fall inside Check's length window.

use std::fs;

use rally::config::Config;
use rally::llm::BackendKind;
use rally::policy::PolicyKind;
use rally::runner::RunSetup;

use crate::support::{json, ok, small_config};

fn rally_rules(reasoning: bool) -> Config {
    let mut c = small_config(11, 6, 200, PolicyKind::Rally);
    c.llm.backend = BackendKind::Rules;
    c.llm.rules_reasoning = reasoning;
    c
}

#[test]
fn the_teachers_reasoning_changes_no_decision() {
    let plain = RunSetup::new(&rally_rules(false), 1, "test").unwrap();
    let teacher = RunSetup::new(&rally_rules(true), 1, "test").unwrap();
    for seed in [11, 12] {
        let (a, b) = (plain.run(seed, &mut ()), teacher.run(seed, &mut ()));
        assert_eq!(a.reward.to_bits(), b.reward.to_bits(), "seed {seed}");
        assert_eq!(
            (a.info, a.decisions, a.goal_changes),
            (b.info, b.decisions, b.goal_changes),
            "seed {seed}"
        );
        assert_eq!(a.llm.calls, b.llm.calls);
        assert!(a.llm.calls > 0);
    }
}

#[test]
fn collect_gpt_with_the_rules_teacher_gives_samples_export_sft_keeps() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    ok(
        d,
        &[
            "collect-gpt",
            "--episodes",
            "2",
            "--llm",
            "rules",
            "--agents",
            "6",
            "--set",
            "episode.steps=200",
            "--out",
            "col",
            "--quiet",
        ],
    );
    ok(d, &["export-sft", "col", "--out", "sft"]);
    let summary = json(&d.join("sft/rally_sft.summary.json"));
    // 2 episodes x 4 rounds x 6 agents x 2 stages, every one with its prompts.
    assert_eq!(summary["candidates"], 96, "{summary}");
    assert_eq!(summary["calls_without_prompt"], 0);
    let failing = &summary["dropped_failing"];
    assert_eq!((failing["goal"].as_u64(), failing["symbols"].as_u64()), (Some(0), Some(0)), "{summary}");
    let kept = summary["kept"].as_u64().unwrap();
    assert!(kept >= 48, "at least half kept: {summary}");
    let data: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(d.join("sft/rally_sft.json")).unwrap()).unwrap();
    let records = data.as_array().unwrap();
    assert_eq!(records.len() as u64, kept);
    for r in records {
        let turns = r["conversations"].as_array().unwrap();
        let (question, reply) = (turns[0]["value"].as_str().unwrap(), turns[1]["value"].as_str().unwrap());
        assert!(question.contains("You are UAV"), "{question}");
        assert!(!r["system"].as_str().unwrap().is_empty());
        // Reasoning first, then the one answer sentence, as the plain rules backend writes it.
        let last = reply.lines().last().unwrap();
        assert!(
            last.starts_with("My role is ") || last.starts_with("I recommend going to target ["),
            "{reply}"
        );
        assert!(reply.starts_with("Me: UAV ") || reply.starts_with("Threat: "), "{reply}");
        assert_eq!(reply.matches("My role is").count(), usize::from(last.starts_with("My role is")));
        // Check's window at 4 characters a token: 200 to 400 tokens.
        let tokens = reply.chars().count().div_ceil(4);
        assert!((200..=400).contains(&tokens), "{tokens} tokens: {reply}");
    }
}

#[test]
fn answer_only_targets_and_balanced_stages_keep_the_checked_samples_in_even_shares() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let collect = ["collect-gpt", "--episodes", "2", "--llm", "rules", "--agents", "6"];
    ok(d, &[&collect[..], &["--set", "episode.steps=200", "--out", "col", "--quiet"]].concat());
    ok(d, &["export-sft", "col", "--out", "full"]);
    let full = json(&d.join("full/rally_sft.summary.json"));
    let kept = |s: &serde_json::Value, stage: &str| s["stages"][stage]["kept"].as_u64().unwrap();
    let (init, cons) = (kept(&full, "init"), kept(&full, "cons"));
    assert_ne!(
        init, cons,
        "the Check keeps the stages unevenly here, so there is something to balance: {full}"
    );
    ok(
        d,
        &[
            "export-sft",
            "col",
            "--out",
            "short",
            "--set",
            "sft.target=answer-only",
            "--set",
            "sft.balance_stages=true",
        ],
    );
    let short = json(&d.join("short/rally_sft.summary.json"));
    let n = init.min(cons);
    assert_eq!((kept(&short, "init"), kept(&short, "cons")), (n, n), "{short}");
    assert_eq!(short["kept"].as_u64(), Some(2 * n));
    assert_eq!(short["balanced_out"].as_u64(), Some(init.max(cons) - n));
    let records = |dir: &str| -> Vec<serde_json::Value> {
        serde_json::from_str(&fs::read_to_string(d.join(dir).join("rally_sft.json")).unwrap()).unwrap()
    };
    let (long, answers) = (records("full"), records("short"));
    // Every short target is one answer sentence, and it is the last line of a kept full reply to
    // the same question.
    for r in &answers {
        let turns = r["conversations"].as_array().unwrap();
        let reply = turns[1]["value"].as_str().unwrap();
        assert_eq!(reply.lines().count(), 1, "{reply}");
        assert!(
            reply.starts_with("My role is ") || reply.starts_with("I recommend going to target ["),
            "{reply}"
        );
        let same =
            long.iter().find(|l| l["conversations"][0] == turns[0]).expect("the same question, kept in full");
        assert_eq!(same["conversations"][1]["value"].as_str().unwrap().lines().last(), Some(reply));
    }
    // The thinned-out samples are marked in the side file; the rest point at their records.
    let samples = crate::support::jsonl(&d.join("short/rally_sft.samples.jsonl"));
    let out = samples.iter().filter(|m| m["balanced_out"] == true).count() as u64;
    assert_eq!(out, init.max(cons) - n);
    assert_eq!(samples.iter().filter(|m| m["index"].is_u64()).count(), answers.len());
}

#[test]
fn a_replay_of_the_teachers_own_answers_agrees_with_it_on_every_call() {
    // The rules run, recorded; replayed, each answer is the teacher's own for the same call, so
    // the agreement a model-backed run reports (llm.json's per-stage `teacher`) must be total.
    let tmp = tempfile::tempdir().unwrap();
    let common =
        ["--policy", "rally", "--agents", "4", "--episodes", "1", "--set", "episode.steps=150", "--quiet"];
    ok(
        tmp.path(),
        &[&["eval", "--llm", "rules", "--record", "logs", "--out", "rules"][..], &common].concat(),
    );
    let rules = json(&tmp.path().join("rules/llm.json"));
    for stage in ["init", "cons"] {
        assert!(rules["total"]["stages"][stage].get("teacher").is_none(), "the rules compare with nobody");
    }
    ok(
        tmp.path(),
        &[&["eval", "--llm", "replay", "--set", "llm.replay=logs", "--out", "re"][..], &common].concat(),
    );
    let replay = json(&tmp.path().join("re/llm.json"));
    for stage in ["init", "cons"] {
        let s = &replay["total"]["stages"][stage];
        assert_eq!(s["calls"].as_u64(), Some(12), "{s}");
        assert_eq!(
            (s["teacher"]["compared"].as_u64(), s["teacher"]["agree"].as_u64()),
            (Some(12), Some(12)),
            "{s}"
        );
    }
}
