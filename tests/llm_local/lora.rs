//! The LoRA merge on the real model (SmolLM2-135M-Instruct, `RALLY_GGUF`, as in `llm_local`): a
//! hand-made adapter on layer 0's attention merged at load (`llm.local.lora`) and merged into a
//! file (`rally merge-lora`, the llama.cpp server's route) gives the same answers, so both routes
//! run the same weights; and an adapter that does not fit the model is a one-line error naming
//! the adapter file and the tensor, exit code 2.

use std::fs;
use std::path::Path;

use crate::lora::safetensors;
use crate::support::{command, json, llm_threads, need_env, streams, text};

/// SmolLM2-135M: 576 wide, 9 query heads and 3 KV heads of 64.
const WIDTH: usize = 576;
const KV: usize = 192;
const RANK: usize = 4;

/// Small seeded values (a fixed LCG), so the adapter moves the model without wrecking it.
fn values(n: usize, seed: u64) -> Vec<f32> {
    let mut x = seed;
    (0..n)
        .map(|_| {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((x >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 0.2
        })
        .collect()
}

/// An adapter on q, k and v of layer 0; `a_in` is lora_A's input width (the model's is 576).
fn write_adapter(dir: &Path, a_in: usize) {
    let p = "base_model.model.model.layers.0.self_attn";
    let mut t: Vec<(String, Vec<usize>, Vec<f32>)> = Vec::new();
    for (k, (proj, out)) in [("q_proj", WIDTH), ("k_proj", KV), ("v_proj", KV)].into_iter().enumerate() {
        t.push((
            format!("{p}.{proj}.lora_A.weight"),
            vec![RANK, a_in],
            values(RANK * a_in, 2 * k as u64 + 1),
        ));
        t.push((format!("{p}.{proj}.lora_B.weight"), vec![out, RANK], values(out * RANK, 2 * k as u64 + 2)));
    }
    fs::create_dir_all(dir).unwrap();
    let refs: Vec<(&str, Vec<usize>, Vec<f32>)> =
        t.iter().map(|(n, s, v)| (n.as_str(), s.clone(), v.clone())).collect();
    fs::write(dir.join("adapter_model.safetensors"), safetensors(&refs)).unwrap();
    let config = format!(
        r#"{{"peft_type": "LORA", "r": {RANK}, "lora_alpha": 8, "bias": "none", "use_rslora": false,
        "use_dora": false, "fan_in_fan_out": false, "target_modules": ["q_proj", "k_proj", "v_proj"]}}"#
    );
    fs::write(dir.join("adapter_config.json"), config).unwrap();
}

fn eval(dir: &Path, model: &str, out: &str, extra: &[&str]) -> std::process::Output {
    let threads = format!("llm.local.threads={}", llm_threads());
    command(dir, ["eval", "--policy", "rally", "--llm", "local", "--model", model])
        .args(["--agents", "3", "--episodes", "1", "--out", out, "--quiet", "--unconstrained"])
        .args(["--set", "episode.steps=50", "--set", "llm.max_tokens=32", "--set", &threads])
        .args(extra)
        .output()
        .unwrap()
}

#[test]
#[ignore = "needs RALLY_GGUF (a GGUF model; tests/run.sh sets it)"]
fn llm_local_a_lora_merged_at_load_runs_the_weights_merge_lora_writes() {
    let gguf = need_env("RALLY_GGUF", "set RALLY_GGUF to the SmolLM2-135M-Instruct GGUF (tests/run.sh does)");
    let tmp = tempfile::tempdir().unwrap();
    let start = std::time::SystemTime::now();
    write_adapter(&tmp.path().join("adapter"), WIDTH);
    let merged =
        command(tmp.path(), ["merge-lora", "--model", &gguf, "--lora", "adapter", "--out", "merged.gguf"])
            .output()
            .unwrap();
    assert!(merged.status.success(), "{}", streams(&merged));
    assert!(text(&merged.stdout).contains("3 of 272 tensors merged"), "{}", text(&merged.stdout));

    let at_load = eval(tmp.path(), &gguf, "at-load", &["--set", "llm.local.lora=adapter"]);
    assert!(at_load.status.success(), "{}", streams(&at_load));
    let from_file = eval(tmp.path(), "merged.gguf", "from-file", &[]);
    assert!(from_file.status.success(), "{}", streams(&from_file));
    let answers = |run: &str| {
        let llm = json(&tmp.path().join(run).join("llm.json"));
        (llm["total"].clone(), json(&tmp.path().join(run).join("results.json"))["episodes"].clone())
    };
    let (a, b) = (answers("at-load"), answers("from-file"));
    assert_eq!(a.0["calls"].as_u64(), Some(6), "{}", a.0);
    assert_eq!(a, b, "the merge at load and the merged file answer alike");
    // The temporary merged file is gone once the model is loaded.
    let left: Vec<_> = fs::read_dir(std::env::temp_dir())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with("rally-lora-"))
        .filter(|e| e.metadata().and_then(|m| m.modified()).is_ok_and(|t| t >= start))
        .collect();
    assert!(left.is_empty(), "{left:?}");

    // lora_A of 577 inputs does not fit blk.0.attn_q.weight's 576.
    write_adapter(&tmp.path().join("wrong"), WIDTH + 1);
    let bad = eval(tmp.path(), &gguf, "bad", &["--set", "llm.local.lora=wrong"]);
    let err = text(&bad.stderr);
    assert_eq!(bad.status.code(), Some(2), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains("wrong/adapter_model.safetensors") && err.contains("blk.0.attn_k.weight"), "{err}");
}
