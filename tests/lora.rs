//! The LoRA merge (`llm.local.lora`, `rally merge-lora`) on hand-made files: a tiny llama GGUF and
//! a PEFT adapter written here byte by byte (a GGUF writer and reader and a safetensors writer of
//! the test's own, not the library's), so the merged weights are checked against `W + (alpha/r)
//! B A` computed by hand, with the q/k rows in llama.cpp's rotary order; and every malformed or
//! mismatched adapter is a one-line error naming the file and the tensor.

use std::fs;
use std::path::Path;

use rally::nn::{LoraAdapter, merge_lora};

use crate::gguf::{Meta, T, gguf, read_gguf};
use crate::support::{rally, text};

/// A safetensors file of F32 tensors, written by hand (8-byte header length, JSON header, data).
pub fn safetensors(tensors: &[(&str, Vec<usize>, Vec<f32>)]) -> Vec<u8> {
    let mut header = serde_json::Map::new();
    let mut data = Vec::new();
    for (name, shape, values) in tensors {
        let begin = data.len();
        data.extend(values.iter().flat_map(|x| x.to_le_bytes()));
        header.insert(
            name.to_string(),
            serde_json::json!({"dtype": "F32", "shape": shape, "data_offsets": [begin, data.len()]}),
        );
    }
    let header = serde_json::Value::Object(header).to_string();
    let mut b = (header.len() as u64).to_le_bytes().to_vec();
    b.extend(header.as_bytes());
    b.extend(data);
    b
}

/// The base model: llama, 2 heads of 4 (q: 8 rows), 1 KV head (k: 4 rows), inputs of 2 (3 for v).
fn base(dir: &Path) -> std::path::PathBuf {
    let meta = [
        ("general.architecture", Meta::Str("llama")),
        ("llama.attention.head_count", Meta::U32(2)),
        ("llama.attention.head_count_kv", Meta::U32(1)),
        ("tokenizer.chat_template", Meta::Str("<|im_start|>{{ m }}")),
        ("tokenizer.ggml.tokens", Meta::Strs(&["a", "b", "<|im_start|>"])),
    ];
    let tensors = [
        T { name: "blk.0.attn_q.weight", dims: vec![8, 2], data: vec![0.0; 16], f16: false },
        T { name: "blk.0.attn_k.weight", dims: vec![4, 2], data: vec![1.0; 8], f16: false },
        T {
            name: "blk.0.attn_v.weight",
            dims: vec![2, 3],
            data: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
            f16: true,
        },
        T { name: "blk.0.attn_norm.weight", dims: vec![2], data: vec![0.5, 0.25], f16: false },
    ];
    let path = dir.join("base.gguf");
    fs::write(&path, gguf(&meta, &tensors)).unwrap();
    path
}

const P: &str = "base_model.model.model.layers.0.";

/// The adapter: r 2, alpha 4 (s = 2), on q, k and v of layer 0, with factors chosen so that
/// `B A` is easy by hand. `edit` may change the tensors before they are written.
fn adapter(
    dir: &Path,
    config: &str,
    edit: impl FnOnce(&mut Vec<(String, Vec<usize>, Vec<f32>)>),
) -> std::path::PathBuf {
    let q_b: Vec<f32> = (0..8).flat_map(|k| [k as f32, 0.0]).collect();
    let k_b: Vec<f32> = (0..4).flat_map(|k| [k as f32, 0.0]).collect();
    let mut t: Vec<(String, Vec<usize>, Vec<f32>)> = vec![
        (format!("{P}self_attn.q_proj.lora_A.weight"), vec![2, 2], vec![1.0, 0.0, 0.0, 0.0]),
        (format!("{P}self_attn.q_proj.lora_B.weight"), vec![8, 2], q_b),
        (format!("{P}self_attn.k_proj.lora_A.weight"), vec![2, 2], vec![0.0, 1.0, 0.0, 0.0]),
        (format!("{P}self_attn.k_proj.lora_B.weight"), vec![4, 2], k_b),
        (format!("{P}self_attn.v_proj.lora_A.weight"), vec![2, 3], vec![1.0, 0.0, 1.0, 0.0, 1.0, 0.0]),
        (format!("{P}self_attn.v_proj.lora_B.weight"), vec![2, 2], vec![1.0, 0.0, 0.0, 2.0]),
    ];
    edit(&mut t);
    let d = dir.join("adapter");
    fs::create_dir_all(&d).unwrap();
    let refs: Vec<(&str, Vec<usize>, Vec<f32>)> =
        t.iter().map(|(n, s, v)| (n.as_str(), s.clone(), v.clone())).collect();
    fs::write(d.join("adapter_model.safetensors"), safetensors(&refs)).unwrap();
    fs::write(d.join("adapter_config.json"), config).unwrap();
    d
}

const CONFIG: &str = r#"{"peft_type": "LORA", "r": 2, "lora_alpha": 4, "lora_dropout": 0.0, "bias": "none",
  "target_modules": ["q_proj", "k_proj", "v_proj"], "use_rslora": false, "use_dora": false,
  "fan_in_fan_out": false, "modules_to_save": null, "rank_pattern": {}, "alpha_pattern": {}}"#;

#[test]
fn merged_weights_are_w_plus_alpha_over_r_b_a_with_q_and_k_rows_in_rotary_order() {
    let dir = tempfile::tempdir().unwrap();
    let base = base(dir.path());
    let a = LoraAdapter::open(&adapter(dir.path(), CONFIG, |_| {})).unwrap();
    assert_eq!((a.rank, a.alpha, a.scaling()), (2, 4.0, 2.0));
    let (bytes, report) = merge_lora(&base, &a, 1.0).unwrap();
    assert_eq!((report.merged, report.tensors, report.scaling, report.bytes), (3, 4, 2.0, bytes.len()));
    let m = read_gguf(&bytes);
    // v (F16 in the base, so F16 merged): W + 2 B A = [[1,2,3],[4,5,6]] + 2 [[1,0,1],[0,2,0]].
    assert_eq!(m.tensors["blk.0.attn_v.weight"], (1, vec![2, 3], vec![3.0, 2.0, 5.0, 4.0, 9.0, 6.0]));
    // q: B A has row k = [k, 0] in Hugging Face order; llama.cpp's order within a head of 4 is
    // rows 0, 2, 1, 3 (first halves and second halves interleaved), so row i is 2 [perm(i), 0].
    let q: Vec<f32> = [0, 2, 1, 3, 4, 6, 5, 7].iter().flat_map(|&k| [2.0 * k as f32, 0.0]).collect();
    assert_eq!(m.tensors["blk.0.attn_q.weight"], (0, vec![8, 2], q));
    // k: one KV head of 4 rows, permuted the same way, on a base of ones; B A row k = [0, k].
    let k: Vec<f32> = [0, 2, 1, 3].iter().flat_map(|&k| [1.0, 1.0 + 2.0 * k as f32]).collect();
    assert_eq!(m.tensors["blk.0.attn_k.weight"], (0, vec![4, 2], k));
    // Everything else is the base's: the norm, the chat template, the tokens.
    assert_eq!(m.tensors["blk.0.attn_norm.weight"], (0, vec![2], vec![0.5, 0.25]));
    assert_eq!(m.strings["tokenizer.chat_template"], "<|im_start|>{{ m }}");
    assert_eq!(m.strings["tokenizer.ggml.tokens"], "a|b|<|im_start|>");
    assert_eq!(m.u32s["llama.attention.head_count_kv"], 1);
    assert_eq!(m.strings["rally.lora.adapter"], "adapter");
    assert_eq!(m.u32s["rally.lora.merged"], 3);

    // The scale multiplies s; 0 gives the base back; the merge is the same bytes every time.
    let (half_bytes, half) = merge_lora(&base, &a, 0.25).unwrap();
    assert_eq!(half.scaling, 0.5);
    let v = &read_gguf(&half_bytes).tensors["blk.0.attn_v.weight"].2;
    assert_eq!(v, &vec![1.5, 2.0, 3.5, 4.0, 6.0, 6.0]);
    let zero = read_gguf(&merge_lora(&base, &a, 0.0).unwrap().0);
    assert_eq!(zero.tensors["blk.0.attn_v.weight"].2, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    assert_eq!(zero.tensors["blk.0.attn_q.weight"].2, vec![0.0; 16]);
    assert_eq!(merge_lora(&base, &a, 1.0).unwrap().0, bytes);

    // rsLoRA scales by alpha / sqrt(r).
    let rs = CONFIG.replace("\"use_rslora\": false", "\"use_rslora\": true");
    let b = LoraAdapter::open(&adapter(dir.path(), &rs, |_| {})).unwrap();
    assert_eq!(b.scaling(), 4.0 / 2f64.sqrt());
}

/// The error of opening or merging an adapter with `config` and tensors changed by `edit`.
fn merge_error(config: &str, edit: impl FnOnce(&mut Vec<(String, Vec<usize>, Vec<f32>)>)) -> String {
    let dir = tempfile::tempdir().unwrap();
    let base = base(dir.path());
    let path = adapter(dir.path(), config, edit);
    let err = match LoraAdapter::open(&path) {
        Err(e) => e,
        Ok(a) => merge_lora(&base, &a, 1.0).expect_err("the merge should fail"),
    };
    let msg = err.to_string();
    assert!(!msg.contains('\n'), "one line: {msg}");
    msg
}

#[test]
fn a_malformed_or_mismatched_adapter_is_one_line_naming_the_file_and_tensor() {
    // B's rows do not fit v's 2 output rows.
    let msg = merge_error(CONFIG, |t| t[5] = (t[5].0.clone(), vec![3, 2], vec![0.0; 6]));
    assert!(
        msg.contains("adapter_model.safetensors")
            && msg.contains("v_proj")
            && msg.contains("blk.0.attn_v.weight"),
        "{msg}"
    );
    // A's inputs do not fit q's 2 inputs.
    let msg = merge_error(CONFIG, |t| t[0] = (t[0].0.clone(), vec![2, 3], vec![0.0; 6]));
    assert!(msg.contains("q_proj") && msg.contains("blk.0.attn_q.weight"), "{msg}");
    // A layer the base does not have.
    let msg = merge_error(CONFIG, |t| {
        t.push((
            "base_model.model.model.layers.7.mlp.up_proj.lora_A.weight".into(),
            vec![2, 2],
            vec![0.0; 4],
        ));
        t.push((
            "base_model.model.model.layers.7.mlp.up_proj.lora_B.weight".into(),
            vec![2, 2],
            vec![0.0; 4],
        ));
    });
    assert!(msg.contains("adapter_model.safetensors") && msg.contains("blk.7.ffn_up.weight"), "{msg}");
    // A factor without its partner, a rank that is not the config's, a tensor that is no factor.
    let msg = merge_error(CONFIG, |t| {
        t.remove(5);
    });
    assert!(msg.contains("v_proj") && msg.contains("missing"), "{msg}");
    let msg = merge_error(&CONFIG.replace("\"r\": 2", "\"r\": 4"), |_| {});
    assert!(msg.contains("rank 2") && msg.contains("r = 4"), "{msg}");
    let msg =
        merge_error(CONFIG, |t| t.push(("base_model.model.lm_head.weight".into(), vec![2, 2], vec![0.0; 4])));
    assert!(msg.contains("lm_head.weight") && msg.contains("not a LoRA factor"), "{msg}");
    let msg = merge_error(CONFIG, |t| {
        t.push(("base_model.model.model.embed_tokens.lora_A.weight".into(), vec![2, 2], vec![0.0; 4]));
        t.push(("base_model.model.model.embed_tokens.lora_B.weight".into(), vec![2, 2], vec![0.0; 4]));
    });
    assert!(msg.contains("embed_tokens") && msg.contains("no llama.cpp weight"), "{msg}");
    // What the merge cannot honour is refused by the config file's name.
    let msg = merge_error(&CONFIG.replace("\"use_dora\": false", "\"use_dora\": true"), |_| {});
    assert!(msg.contains("adapter_config.json") && msg.contains("DoRA"), "{msg}");
    let msg = merge_error(
        &CONFIG.replace("\"modules_to_save\": null", "\"modules_to_save\": [\"lm_head\"]"),
        |_| {},
    );
    assert!(msg.contains("adapter_config.json") && msg.contains("modules_to_save"), "{msg}");
    let msg = merge_error("{\"r\": 2", |_| {});
    assert!(msg.contains("adapter_config.json"), "{msg}");

    // Not a safetensors file; not a GGUF base.
    let dir = tempfile::tempdir().unwrap();
    let d = adapter(dir.path(), CONFIG, |_| {});
    fs::write(d.join("adapter_model.safetensors"), b"not a tensor file").unwrap();
    let msg = LoraAdapter::open(&d).unwrap_err().to_string();
    assert!(msg.contains("adapter_model.safetensors") && msg.contains("not a safetensors file"), "{msg}");
    let d = adapter(dir.path(), CONFIG, |_| {});
    let a = LoraAdapter::open(&d).unwrap();
    fs::write(dir.path().join("bad.gguf"), b"GGUX and more").unwrap();
    let msg = merge_lora(&dir.path().join("bad.gguf"), &a, 1.0).unwrap_err().to_string();
    assert!(msg.contains("bad.gguf") && msg.contains("not a GGUF file"), "{msg}");
}

#[test]
fn merge_lora_writes_the_merged_file_and_bad_input_exits_2_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let base = base(dir.path());
    let d = adapter(dir.path(), CONFIG, |_| {});
    let out = dir.path().join("merged.gguf");
    let args = [
        "merge-lora",
        "--model",
        base.to_str().unwrap(),
        "--lora",
        d.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    let o = rally(dir.path(), &args);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(text(&o.stdout).contains("3 of 4 tensors merged"), "{}", text(&o.stdout));
    let a = LoraAdapter::open(&d).unwrap();
    assert_eq!(fs::read(&out).unwrap(), merge_lora(&base, &a, 1.0).unwrap().0);
    assert!(!dir.path().join("merged.gguf.partial").exists());

    fs::write(d.join("adapter_config.json"), CONFIG.replace("\"r\": 2", "\"r\": 3")).unwrap();
    let o = rally(dir.path(), &args);
    assert_eq!(o.status.code(), Some(2));
    let err = text(&o.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(
        err.starts_with("rally: ") && err.contains("adapter_model.safetensors") && err.contains("k_proj"),
        "{err}"
    );
    let o = rally(
        dir.path(),
        &["merge-lora", "--model", "b.gguf", "--lora", "x", "--out", "o.gguf", "--scale", "9"],
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o.stderr).contains("--scale 9"), "{}", text(&o.stderr));
}
