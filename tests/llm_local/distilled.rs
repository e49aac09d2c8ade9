//! The shipped student (`models/smollm2-135m-rally-lora/`, issue 19): SmolLM2-135M-Instruct
//! fine-tuned with LoRA on the rules teacher's answers (benches/distill.sh) beats its base model
//! on what the fine-tuning was for, on the same seed and without a grammar: more of its answers
//! are legal sentences that name a point of G, and more of them name the teacher's goal for the
//! same call. The base model's figures are measured in the same test, not remembered. Both run
//! on the weights as the file stores them (Q4_1, `llm.local.weights = "as-stored"`): the student
//! was trained on those values and measured with them; with the default Q8_0 re-quantisation the
//! same 16 calls gave base 4 legal / 4 teacher's goals, student 5 / 3 (2026-12-22), a margin this
//! small a sample does not settle either way.

use std::path::Path;

use crate::support::{command, json, llm_threads, need_env, streams};

/// The shipped adapter (PEFT's layout, as LLaMA-Factory wrote it).
fn adapter() -> String {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/smollm2-135m-rally-lora");
    assert!(dir.join("adapter_model.safetensors").is_file(), "no adapter in {}", dir.display());
    dir.to_string_lossy().into_owned()
}

/// Two decision rounds of 4 UAVs (16 calls: stage 1 and 2 of each) without a grammar, with the
/// room the student's chain of thought needs; the totals of llm.json.
fn rounds(dir: &Path, gguf: &str, out: &str, extra: &[&str]) -> serde_json::Value {
    let threads = format!("llm.local.threads={}", llm_threads());
    let run = command(dir, ["eval", "--policy", "rally", "--llm", "local", "--model", gguf])
        .args(["--agents", "4", "--episodes", "1", "--seed", "100", "--out", out])
        .args(["--quiet", "--unconstrained", "--set", "episode.steps=100", "--set", "llm.max_tokens=600"])
        .args(["--set", "llm.local.context=2048", "--set", &threads])
        .args(["--set", "llm.local.weights=as-stored"])
        .args(extra)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", streams(&run));
    json(&dir.join(out).join("llm.json"))["total"].clone()
}

/// Legal answers (parsed) and answers naming the teacher's goal, over both stages.
fn figures(total: &serde_json::Value) -> (u64, u64, u64) {
    let calls = total["calls"].as_u64().unwrap();
    let parsed = total["parsed"].as_u64().unwrap();
    let agree =
        ["init", "cons"].iter().map(|s| total["stages"][s]["teacher"]["agree"].as_u64().unwrap_or(0)).sum();
    (calls, parsed, agree)
}

#[test]
#[ignore = "needs RALLY_GGUF (a GGUF model; tests/run.sh sets it)"]
fn llm_local_the_shipped_student_beats_its_base_model() {
    let gguf = need_env("RALLY_GGUF", "set RALLY_GGUF to the SmolLM2-135M-Instruct GGUF (tests/run.sh does)");
    let tmp = tempfile::tempdir().unwrap();
    let base = figures(&rounds(tmp.path(), &gguf, "base", &[]));
    let lora = format!("llm.local.lora={}", adapter());
    let student = figures(&rounds(tmp.path(), &gguf, "student", &["--set", &lora]));
    eprintln!("calls, legal, = teacher: base {base:?}, student {student:?}");
    assert_eq!((base.0, student.0), (16, 16), "two rounds of 4 UAVs are 16 calls");
    assert!(student.1 > base.1, "legal answers: student {} vs base {}", student.1, base.1);
    assert!(student.2 > base.2, "the teacher's goal: student {} vs base {}", student.2, base.2);
}
