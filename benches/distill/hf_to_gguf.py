"""Writes a fine-tuned Llama-family model in the Hugging Face layout (safetensors, e.g. what
`llamafactory-cli export` writes after merging a LoRA adapter) as a GGUF file that `rally --llm
local` (llama.cpp) runs, taking every metadata key -- architecture sizes, tokenizer, chat
template -- from the base model's GGUF, so only the weights change.

    python hf_to_gguf.py BASE.gguf HF_DIR OUT.gguf

The tensors are the base GGUF's, in its order: each is read from HF_DIR under its Hugging Face
name, Q and K permuted back to llama.cpp's rotary layout (the inverse of what transformers' GGUF
loader does), stored as F16 (1-D norms stay F32). A tensor missing from HF_DIR, or of
another shape than the base's, is an error naming both names. Written to OUT.partial, then renamed.
"""

import argparse
import os
import re
import sys

import numpy as np

import gguf

LAYER = {
    "attn_norm": "input_layernorm",
    "ffn_norm": "post_attention_layernorm",
    "attn_q": "self_attn.q_proj",
    "attn_k": "self_attn.k_proj",
    "attn_v": "self_attn.v_proj",
    "attn_output": "self_attn.o_proj",
    "ffn_gate": "mlp.gate_proj",
    "ffn_up": "mlp.up_proj",
    "ffn_down": "mlp.down_proj",
}
GLOBAL = {"token_embd": "model.embed_tokens", "output_norm": "model.norm", "output": "lm_head"}


def hf_name(name: str) -> str:
    """The Hugging Face name of GGUF tensor `name` (llama architecture)."""
    m = re.fullmatch(r"blk\.(\d+)\.(\w+)\.weight", name)
    if m and m.group(2) in LAYER:
        return f"model.layers.{m.group(1)}.{LAYER[m.group(2)]}.weight"
    m = re.fullmatch(r"(\w+)\.weight", name)
    if m and m.group(1) in GLOBAL:
        return f"{GLOBAL[m.group(1)]}.weight"
    raise SystemExit(f"hf_to_gguf: no Hugging Face name known for GGUF tensor {name}")


def permute(w: np.ndarray, heads: int) -> np.ndarray:
    """llama.cpp's rotary layout of a Q or K projection with `heads` heads (rows = heads x dim)."""
    return w.reshape(heads, 2, w.shape[0] // heads // 2, *w.shape[1:]).swapaxes(1, 2).reshape(w.shape)


def load_hf(hf_dir: str) -> dict:
    from safetensors import safe_open

    files = sorted(f for f in os.listdir(hf_dir) if f.endswith(".safetensors"))
    if not files:
        raise SystemExit(f"hf_to_gguf: {hf_dir} has no .safetensors file")
    out = {}
    for f in files:
        with safe_open(os.path.join(hf_dir, f), framework="pt") as s:
            for k in s.keys():
                out[k] = s.get_tensor(k).float().numpy()
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("base")
    p.add_argument("hf_dir")
    p.add_argument("out")
    a = p.parse_args()

    base = gguf.GGUFReader(a.base)
    arch = base.fields["general.architecture"].contents()
    if arch != "llama":
        raise SystemExit(f"hf_to_gguf: {a.base}: architecture {arch!r}, only 'llama' (SmolLM2, Llama) is mapped")
    heads = int(base.fields["llama.attention.head_count"].contents())
    kv_heads = int(base.fields["llama.attention.head_count_kv"].contents())
    weights = load_hf(a.hf_dir)

    tmp = a.out + ".partial"
    w = gguf.GGUFWriter(tmp, arch=arch)
    for key, field in base.fields.items():
        if key.startswith("GGUF.") or key in ("general.architecture", "general.file_type"):
            continue
        vtype = gguf.GGUFValueType(field.types[0])
        sub = gguf.GGUFValueType(field.types[-1]) if vtype == gguf.GGUFValueType.ARRAY else None
        w.add_key_value(key, field.contents(), vtype, sub_type=sub)
    w.add_file_type(gguf.LlamaFileType.MOSTLY_F16)

    for t in base.tensors:
        name = hf_name(t.name)
        if name not in weights:
            raise SystemExit(f"hf_to_gguf: {a.hf_dir} has no tensor {name} (for {t.name})")
        x = weights[name]
        if t.name.endswith("attn_q.weight"):
            x = permute(x, heads)
        elif t.name.endswith("attn_k.weight"):
            x = permute(x, kv_heads)
        # GGUF lists dimensions fastest first; numpy's last axis is the fastest.
        want = tuple(int(d) for d in reversed(t.shape.tolist()))
        if x.shape != want:
            raise SystemExit(f"hf_to_gguf: {name} has shape {x.shape}, the base's {t.name} {want}")
        w.add_tensor(t.name, x.astype(np.float32 if x.ndim == 1 else np.float16))
    w.write_header_to_file()
    w.write_kv_data_to_file()
    w.write_tensors_to_file()
    w.close()
    os.replace(tmp, a.out)
    print(f"hf_to_gguf: wrote {a.out} ({len(base.tensors)} tensors, F16)", file=sys.stderr)


if __name__ == "__main__":
    main()
