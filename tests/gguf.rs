//! GGUF files written and read byte by byte by the tests' own code (not the library's), shared by
//! the LoRA merge tests (`lora.rs`), and the re-quantisation of a model's block-quantised weights
//! (`llm.local.weights`): a hand-made Q4_1 tensor re-quantised to Q8_0 is checked against Q8_0's
//! definition (per block of 32, `d = max |x| / 127` stored as f16, `q = round(x / d)`), float
//! tensors and metadata come through unchanged, and a file already of the target type needs
//! nothing.

use std::collections::BTreeMap;

use rally::nn::{WeightType, needs_requantizing, rewrite_gguf};

/// A metadata value of the hand-written GGUF.
pub(crate) enum Meta {
    U32(u32),
    Str(&'static str),
    Strs(&'static [&'static str]),
}

/// A tensor of the hand-written GGUF: `[out, in]` (or `[len]`) row-major, stored F32 or F16.
pub(crate) struct T {
    pub(crate) name: &'static str,
    pub(crate) dims: Vec<usize>,
    pub(crate) data: Vec<f32>,
    pub(crate) f16: bool,
}

fn put_str(b: &mut Vec<u8>, s: &str) {
    b.extend((s.len() as u64).to_le_bytes());
    b.extend(s.as_bytes());
}

/// f32 -> IEEE half bits, for the values used here (exactly representable, normal or zero).
pub(crate) fn half(x: f32) -> u16 {
    if x == 0.0 {
        return 0;
    }
    let bits = x.to_bits();
    let sign = ((bits >> 16) & 0x8000) as u16;
    let exp = ((bits >> 23) & 0xff) as i32 - 127 + 15;
    let mant = ((bits >> 13) & 0x3ff) as u16;
    assert!((1..31).contains(&exp) && bits & 0x1fff == 0, "{x} is not an exact half");
    sign | ((exp as u16) << 10) | mant
}

pub(crate) fn from_half(h: u16) -> f32 {
    let sign = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = ((h >> 10) & 0x1f) as i32;
    let mant = (h & 0x3ff) as f32;
    match exp {
        0 => sign * mant * 2f32.powi(-24),
        _ => sign * (1.0 + mant / 1024.0) * 2f32.powi(exp - 15),
    }
}

/// A GGUF v3 file (32-byte alignment) of `meta` and `tensors`.
pub(crate) fn gguf(meta: &[(&str, Meta)], tensors: &[T]) -> Vec<u8> {
    gguf_with(meta, tensors, &[])
}

/// A tensor stored as the given ggml type's raw bytes (blocks written by the test).
pub(crate) struct Raw {
    pub(crate) name: &'static str,
    pub(crate) dims: Vec<usize>,
    pub(crate) ty: u32,
    pub(crate) bytes: Vec<u8>,
}

/// A GGUF v3 file of `meta`, the float `tensors` and then the `raw` ones.
pub(crate) fn gguf_with(meta: &[(&str, Meta)], tensors: &[T], raw: &[Raw]) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend(b"GGUF");
    b.extend(3u32.to_le_bytes());
    b.extend(((tensors.len() + raw.len()) as u64).to_le_bytes());
    b.extend((meta.len() as u64).to_le_bytes());
    for (k, v) in meta {
        put_str(&mut b, k);
        match v {
            Meta::U32(n) => {
                b.extend(4u32.to_le_bytes());
                b.extend(n.to_le_bytes());
            }
            Meta::Str(s) => {
                b.extend(8u32.to_le_bytes());
                put_str(&mut b, s);
            }
            Meta::Strs(items) => {
                b.extend(9u32.to_le_bytes());
                b.extend(8u32.to_le_bytes());
                b.extend((items.len() as u64).to_le_bytes());
                items.iter().for_each(|s| put_str(&mut b, s));
            }
        }
    }
    // (name, dims, ggml type, bytes): GGML_TYPE_F32 = 0, F16 = 1.
    let mut blobs: Vec<(&str, &[usize], u32, Vec<u8>)> = tensors
        .iter()
        .map(|t| {
            let bytes = if t.f16 {
                t.data.iter().flat_map(|&x| half(x).to_le_bytes()).collect()
            } else {
                t.data.iter().flat_map(|x| x.to_le_bytes()).collect()
            };
            (t.name, t.dims.as_slice(), u32::from(t.f16), bytes)
        })
        .collect();
    blobs.extend(raw.iter().map(|r| (r.name, r.dims.as_slice(), r.ty, r.bytes.clone())));
    let mut offset = 0u64;
    for (name, dims, ty, blob) in &blobs {
        put_str(&mut b, name);
        b.extend((dims.len() as u32).to_le_bytes());
        dims.iter().rev().for_each(|&d| b.extend((d as u64).to_le_bytes()));
        b.extend(ty.to_le_bytes());
        b.extend(offset.to_le_bytes());
        offset += (blob.len() as u64).div_ceil(32) * 32;
    }
    for (_, _, _, blob) in &blobs {
        b.resize(b.len().div_ceil(32) * 32, 0);
        b.extend(blob);
    }
    b
}

/// What the test's own reader finds in a GGUF file: string / u32 metadata and F32 / F16 / Q4_1 /
/// Q8_0 tensors as f32 values with their ggml type.
#[derive(Default)]
pub(crate) struct Read {
    pub(crate) strings: BTreeMap<String, String>,
    pub(crate) u32s: BTreeMap<String, u32>,
    pub(crate) keys: Vec<String>,
    pub(crate) tensors: BTreeMap<String, (u32, Vec<usize>, Vec<f32>)>,
}

/// A little-endian cursor over a file's bytes.
struct Bytes<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Bytes<'a> {
    fn take(&mut self, n: usize) -> &'a [u8] {
        let s = &self.b[self.at..self.at + n];
        self.at += n;
        s
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take(4).try_into().unwrap())
    }
    fn u64(&mut self) -> usize {
        u64::from_le_bytes(self.take(8).try_into().unwrap()) as usize
    }
    fn str(&mut self) -> String {
        let n = self.u64();
        String::from_utf8(self.take(n).to_vec()).unwrap()
    }
}

pub(crate) fn read_gguf(bytes: &[u8]) -> Read {
    let mut c = Bytes { b: bytes, at: 0 };
    assert_eq!(c.take(4), b"GGUF");
    let version = c.u32();
    assert!(version == 2 || version == 3);
    let (n_tensors, n_kv) = (c.u64(), c.u64());
    let mut out = Read::default();
    for _ in 0..n_kv {
        let key = c.str();
        match c.u32() {
            4 => {
                let v = c.u32();
                out.u32s.insert(key.clone(), v);
            }
            6 => {
                c.take(4);
            }
            8 => {
                let v = c.str();
                out.strings.insert(key.clone(), v);
            }
            9 => {
                assert_eq!(c.u32(), 8, "{key}: an array of strings");
                let n = c.u64();
                let items: Vec<String> = (0..n).map(|_| c.str()).collect();
                out.strings.insert(key.clone(), items.join("|"));
            }
            other => panic!("{key}: metadata type {other} not used here"),
        }
        out.keys.push(key);
    }
    let mut infos = Vec::new();
    for _ in 0..n_tensors {
        let name = c.str();
        let nd = c.u32() as usize;
        let mut dims: Vec<usize> = (0..nd).map(|_| c.u64()).collect();
        dims.reverse();
        let ty = c.u32();
        let offset = c.u64();
        infos.push((name, dims, ty, offset));
    }
    let start = c.at.div_ceil(32) * 32;
    for (name, dims, ty, offset) in infos {
        let n: usize = dims.iter().product();
        let p = start + offset;
        let values = match ty {
            0 => (0..n)
                .map(|i| f32::from_le_bytes(bytes[p + 4 * i..p + 4 * i + 4].try_into().unwrap()))
                .collect(),
            1 => (0..n)
                .map(|i| from_half(u16::from_le_bytes([bytes[p + 2 * i], bytes[p + 2 * i + 1]])))
                .collect(),
            // Q4_1: blocks of 32 as f16 d, f16 m, 16 bytes (element j in the low nibble of byte
            // j, element j + 16 in its high nibble); x = d q + m.
            3 => (0..n)
                .map(|i| {
                    let (blk, j) = (p + 20 * (i / 32), i % 32);
                    let d = from_half(u16::from_le_bytes([bytes[blk], bytes[blk + 1]]));
                    let m = from_half(u16::from_le_bytes([bytes[blk + 2], bytes[blk + 3]]));
                    let byte = bytes[blk + 4 + j % 16];
                    let q = if j < 16 { byte & 0xf } else { byte >> 4 };
                    d * f32::from(q) + m
                })
                .collect(),
            // Q8_0: blocks of 32 as f16 d and 32 signed bytes; x = d q.
            8 => (0..n)
                .map(|i| {
                    let (blk, j) = (p + 34 * (i / 32), i % 32);
                    let d = from_half(u16::from_le_bytes([bytes[blk], bytes[blk + 1]]));
                    d * f32::from(bytes[blk + 2 + j] as i8)
                })
                .collect(),
            other => panic!("{name}: ggml type {other} not used here"),
        };
        out.tensors.insert(name, (ty, dims, values));
    }
    out
}

/// A Q4_1 tensor of `rows` x 32 values: block r has d = 0.5 (r + 1), m = -2, q_j = (j + r) mod 16.
fn q4_1(rows: usize) -> (Raw, Vec<f32>) {
    let mut bytes = Vec::new();
    let mut values = Vec::new();
    for r in 0..rows {
        let d = 0.5 * (r + 1) as f32;
        bytes.extend(half(d).to_le_bytes());
        bytes.extend(half(-2.0).to_le_bytes());
        let q = |j: usize| ((j + r) % 16) as u8;
        bytes.extend((0..16).map(|j| q(j) | (q(j + 16) << 4)));
        values.extend((0..32).map(|j| d * f32::from(q(j)) - 2.0));
    }
    (Raw { name: "blk.0.ffn_up.weight", dims: vec![rows, 32], ty: 3, bytes }, values)
}

fn model(dir: &std::path::Path, rows: usize) -> (std::path::PathBuf, Vec<f32>) {
    let meta = [("general.architecture", Meta::Str("llama")), ("general.file_type", Meta::U32(3))];
    let norm = T { name: "blk.0.attn_norm.weight", dims: vec![3], data: vec![0.5, 0.25, 1.0], f16: false };
    let (raw, values) = q4_1(rows);
    let path = dir.join("model.gguf");
    std::fs::write(&path, gguf_with(&meta, &[norm], &[raw])).unwrap();
    (path, values)
}

#[test]
fn q4_1_weights_requantised_to_q8_0_follow_q8_0s_definition_and_the_rest_is_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let (path, x) = model(dir.path(), 3);
    // The test's reader reads the base's Q4_1 blocks back to the values written.
    let base = read_gguf(&std::fs::read(&path).unwrap());
    assert_eq!(base.tensors["blk.0.ffn_up.weight"].2, x);
    assert!(needs_requantizing(&path, WeightType::Q8_0).unwrap());
    let (bytes, report) = rewrite_gguf(&path, None, Some(WeightType::Q8_0)).unwrap();
    assert_eq!((report.merged, report.requantized, report.tensors), (0, 1, 2));
    let out = read_gguf(&bytes);
    let (ty, dims, y) = &out.tensors["blk.0.ffn_up.weight"];
    assert_eq!((*ty, dims.clone()), (8, vec![3, 32]), "Q8_0 is ggml type 8");
    for (r, (xs, ys)) in x.chunks(32).zip(y.chunks(32)).enumerate() {
        let amax = xs.iter().fold(0f32, |a, v| a.max(v.abs()));
        // q is rounded with d = max |x| / 127; d is then stored as f16.
        let exact = amax / 127.0;
        let d = from_half(half_round(exact));
        let bound = 0.5 * exact + 127.0 * (d - exact).abs() + 1e-6;
        for (a, b) in xs.iter().zip(ys) {
            let q = (a / exact).round();
            assert!((b - d * q).abs() <= 1e-6 * amax, "row {r}: {a} -> {b}, want {}", d * q);
            assert!((b - a).abs() <= bound, "row {r}: {a} -> {b} is more than half a step off");
        }
    }
    assert_eq!(out.tensors["blk.0.attn_norm.weight"], (0, vec![3], vec![0.5, 0.25, 1.0]));
    assert_eq!(out.strings["general.architecture"], "llama");
    assert_eq!(out.strings["rally.requantized.type"], "q8_0");
    assert_eq!(out.u32s["rally.requantized.tensors"], 1);
    // The copy is of the target type already: nothing left to do, and nothing for a float model.
    let again = dir.path().join("q8.gguf");
    std::fs::write(&again, &bytes).unwrap();
    assert!(!needs_requantizing(&again, WeightType::Q8_0).unwrap());
    assert!(needs_requantizing(&again, WeightType::F16).unwrap());
    let not_gguf = dir.path().join("x.gguf");
    std::fs::write(&not_gguf, b"not a model").unwrap();
    assert!(!needs_requantizing(&not_gguf, WeightType::Q8_0).unwrap(), "loading it names the fault");
}

#[test]
fn q4_1_weights_as_f16_and_f32_keep_every_value() {
    let dir = tempfile::tempdir().unwrap();
    let (path, x) = model(dir.path(), 2);
    for (to, ty) in [(WeightType::F16, 1), (WeightType::F32, 0)] {
        let (bytes, _) = rewrite_gguf(&path, None, Some(to)).unwrap();
        let (t, _, y) = &read_gguf(&bytes).tensors["blk.0.ffn_up.weight"];
        // Every Q4_1 value here (a multiple of 0.5 below 16) is exact in f16.
        assert_eq!((*t, y), (ty, &x), "{to:?}");
    }
}

/// f32 -> f16 bits, rounded to nearest (for the scales, which are not exact halves).
fn half_round(x: f32) -> u16 {
    let bits = x.to_bits();
    let exp = ((bits >> 23) & 0xff) as i32 - 127 + 15;
    assert!((1..31).contains(&exp), "{x} is out of the normal f16 range");
    let mant = bits & 0x7f_ffff;
    let mut h = ((exp as u32) << 10) | (mant >> 13);
    let rest = mant & 0x1fff;
    if rest > 0x1000 || (rest == 0x1000 && h & 1 == 1) {
        h += 1;
    }
    (((bits >> 16) & 0x8000) | h) as u16
}

#[test]
fn the_requantised_copy_is_made_once_in_the_user_cache_named_by_the_models_hash() {
    use sha2::{Digest, Sha256};
    let dir = tempfile::tempdir().unwrap();
    let (path, _) = model(dir.path(), 2);
    let hash: String =
        Sha256::digest(std::fs::read(&path).unwrap()).iter().map(|b| format!("{b:02x}")).collect();
    let cache = dir.path().join("cache");
    let copy = cache.join("rally/models").join(format!("model.q8_0-{}.gguf", &hash[..16]));
    let eval = |cache: &std::path::Path, extra: &[&str]| {
        let mut args = vec!["eval", "--policy", "rally", "--llm", "local", "--model", "model.gguf"];
        args.extend(["--agents", "2", "--episodes", "1", "--out", "run", "--force", "--quiet"]);
        args.extend(extra);
        crate::support::command(dir.path(), &args).env("XDG_CACHE_HOME", cache).output().unwrap()
    };
    // The hand-made file is no model llama.cpp can run (nor is the engine in every build): the
    // run fails after the copy is made, with one line and exit code 2.
    let first = eval(&cache, &[]);
    assert_eq!(first.status.code(), Some(2), "{}", crate::support::streams(&first));
    assert_eq!(crate::support::text(&first.stderr).trim_end().lines().count(), 1);
    let made = std::fs::metadata(&copy).expect("the q8_0 copy in the user cache").modified().unwrap();
    let (bytes, _) = rewrite_gguf(&path, None, Some(WeightType::Q8_0)).unwrap();
    assert_eq!(std::fs::read(&copy).unwrap(), bytes, "the copy is the re-quantisation of the model");
    eval(&cache, &[]);
    assert_eq!(std::fs::metadata(&copy).unwrap().modified().unwrap(), made, "found, not made again");
    let count = |d: &std::path::Path| std::fs::read_dir(d).unwrap().count();
    let (before, beside) = (count(copy.parent().unwrap()), count(dir.path()));
    eval(&cache, &["--set", "llm.local.weights=as-stored"]);
    eval(&cache, &["--set", "llm.local.weights=f16"]);
    assert_eq!(count(copy.parent().unwrap()), before + 1, "as-stored makes no copy; f16 makes its own");
    assert_eq!(count(dir.path()), beside, "nothing is written beside the model");
    // A cache directory that cannot be made (its parent is a file): the copy goes beside the model.
    let blocked = dir.path().join("model.gguf").join("cache");
    let third = eval(&blocked, &["--set", "llm.local.weights=f32"]);
    assert_eq!(third.status.code(), Some(2), "{}", crate::support::streams(&third));
    assert!(dir.path().join(format!("model.f32-{}.gguf", &hash[..16])).is_file());
}

#[test]
fn a_rewrite_of_a_rewritten_file_holds_each_metadata_key_once() {
    let dir = tempfile::tempdir().unwrap();
    let (path, _) = model(dir.path(), 2);
    let (q8, _) = rewrite_gguf(&path, None, Some(WeightType::Q8_0)).unwrap();
    let q8_path = dir.path().join("q8.gguf");
    std::fs::write(&q8_path, &q8).unwrap();
    let (f16, _) = rewrite_gguf(&q8_path, None, Some(WeightType::F16)).unwrap();
    let read = read_gguf(&f16);
    let mut keys = read.keys.clone();
    keys.sort();
    keys.dedup();
    assert_eq!(keys.len(), read.keys.len(), "{:?}", read.keys);
    assert_eq!(read.strings["rally.requantized.type"], "f16");
}
