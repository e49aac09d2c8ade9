//! [`GgufTokenizer`]: the byte-level BPE tokenizer of a GGUF file, rebuilt from its metadata
//! (vocabulary, merges, token types, pre-tokeniser name, special ids, chat template) with the HF
//! `tokenizers` crate, plus each token's bytes (for decoding and for the logit mask) and the
//! chat template as a [`ChatFormat`]. The only file naming `tokenizers`.

use std::collections::HashMap;

use candle_core::quantized::gguf_file::{Content, Value};
use tokenizers::models::bpe::BPE;
use tokenizers::pre_tokenizers::byte_level::ByteLevel;
use tokenizers::pre_tokenizers::digits::Digits;
use tokenizers::pre_tokenizers::sequence::Sequence;
use tokenizers::{AddedToken, Tokenizer};

use super::LocalError;
use crate::llm::ChatMessage;

/// GGUF token types (llama.cpp's `llama_token_type`).
const TOKEN_CONTROL: i32 = 3;
const TOKEN_USER_DEFINED: i32 = 4;

/// How a chat is laid out in tokens, read from the file's chat template.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ChatFormat {
    /// `<|im_start|>role\n...<|im_end|>\n` (SmolLM2, Qwen2).
    ChatMl,
    /// `<|start_header_id|>role<|end_header_id|>\n\n...<|eot_id|>` (Llama 3).
    Llama3,
}

/// The tokenizer of one model.
pub struct GgufTokenizer {
    inner: Tokenizer,
    /// Each token's bytes; `None` for control tokens (never text, never sampled by the mask).
    bytes: Vec<Option<Vec<u8>>>,
    /// Tokens that end an answer.
    eos: Vec<u32>,
    bos: Option<u32>,
    add_bos: bool,
    format: ChatFormat,
}

fn meta<'a>(ct: &'a Content, key: &str) -> Result<&'a Value, LocalError> {
    ct.metadata.get(key).ok_or_else(|| LocalError::Format(format!("no `{key}` in the metadata")))
}

fn strings(v: &Value, key: &str) -> Result<Vec<String>, LocalError> {
    let bad = || LocalError::Format(format!("`{key}` is not a list of strings"));
    v.to_vec().map_err(|_| bad())?.iter().map(|s| s.to_string().cloned().map_err(|_| bad())).collect()
}

/// GPT-2's byte <-> printable character table (`bytes_to_unicode`), as char -> byte.
fn unicode_to_byte() -> HashMap<char, u8> {
    let mut keep: Vec<u8> = (b'!'..=b'~').chain(0xA1..=0xAC).chain(0xAE..=0xFF).collect();
    let mut map: HashMap<char, u8> = keep.iter().map(|&b| (char::from(b), b)).collect();
    let mut n = 0u32;
    for b in 0..=255u8 {
        if !keep.contains(&b) {
            keep.push(b);
            map.insert(char::from_u32(256 + n).unwrap_or('\0'), b);
            n += 1;
        }
    }
    map
}

impl GgufTokenizer {
    /// The tokenizer of the GGUF file `path` (reads the metadata only).
    pub fn from_file(path: &std::path::Path) -> Result<Self, LocalError> {
        let io =
            |e: std::io::Error| LocalError::Io { path: path.display().to_string(), error: e.to_string() };
        let mut file = std::fs::File::open(path).map_err(io)?;
        let ct = Content::read(&mut file).map_err(|e| LocalError::Format(format!("not a GGUF file: {e}")))?;
        Self::from_gguf(&ct)
    }

    /// The tokenizer described by a GGUF file's metadata.
    pub fn from_gguf(ct: &Content) -> Result<Self, LocalError> {
        let model =
            meta(ct, "tokenizer.ggml.model")?.to_string().map_err(|e| LocalError::Format(e.to_string()))?;
        if model != "gpt2" {
            return Err(LocalError::Unsupported(format!(
                "tokenizer model {model:?} (only byte-level BPE, \"gpt2\", is supported)"
            )));
        }
        let pre = ct
            .metadata
            .get("tokenizer.ggml.pre")
            .and_then(|v| v.to_string().ok())
            .cloned()
            .unwrap_or_else(|| "default".to_string());
        let tokens = strings(meta(ct, "tokenizer.ggml.tokens")?, "tokenizer.ggml.tokens")?;
        let merges = strings(meta(ct, "tokenizer.ggml.merges")?, "tokenizer.ggml.merges")?;
        let types: Vec<i32> = match ct.metadata.get("tokenizer.ggml.token_type") {
            Some(v) => v
                .to_vec()
                .map_err(|e| LocalError::Format(e.to_string()))?
                .iter()
                .map(|t| t.to_i32().unwrap_or(1))
                .collect(),
            None => vec![1; tokens.len()],
        };
        let merges: Vec<(String, String)> = merges
            .iter()
            .map(|m| {
                m.split_once(' ')
                    .map(|(a, b)| (a.to_string(), b.to_string()))
                    .ok_or_else(|| LocalError::Format(format!("merge {m:?} is not two tokens")))
            })
            .collect::<Result<_, _>>()?;
        let vocab: tokenizers::models::bpe::Vocab =
            tokens.iter().enumerate().map(|(i, t)| (t.clone(), i as u32)).collect();
        let bpe = BPE::builder()
            .vocab_and_merges(vocab, merges)
            .build()
            .map_err(|e| LocalError::Format(format!("BPE: {e}")))?;
        let mut inner = Tokenizer::new(bpe);
        let byte_level = ByteLevel::new(false, true, true);
        match pre.as_str() {
            // SmolLM2: every digit alone, then GPT-2's regex (llama.cpp's LLAMA_VOCAB_PRE_TYPE_SMOLLM).
            "smollm" => {
                inner.with_pre_tokenizer(Some(Sequence::new(vec![
                    Digits::new(true).into(),
                    byte_level.into(),
                ])));
            }
            "gpt2" | "default" => {
                inner.with_pre_tokenizer(Some(byte_level));
            }
            other => {
                return Err(LocalError::Unsupported(format!(
                    "pre-tokenizer {other:?} (supported: smollm, gpt2)"
                )));
            }
        }
        let special: Vec<AddedToken> = tokens
            .iter()
            .zip(&types)
            .filter(|(_, t)| **t == TOKEN_CONTROL || **t == TOKEN_USER_DEFINED)
            .map(|(s, _)| AddedToken::from(s.clone(), true))
            .collect();
        inner.add_special_tokens(special).map_err(|e| LocalError::Tokenizer(e.to_string()))?;
        let table = unicode_to_byte();
        let bytes = tokens
            .iter()
            .zip(&types)
            .map(|(s, &t)| {
                if t == TOKEN_CONTROL {
                    return None;
                }
                s.chars().map(|c| table.get(&c).copied()).collect::<Option<Vec<u8>>>()
            })
            .collect();
        let id = |key: &str| ct.metadata.get(key).and_then(|v| v.to_u32().ok());
        let template = ct.metadata.get("tokenizer.chat_template").and_then(|v| v.to_string().ok());
        let format = match template {
            Some(t) if t.contains("<|im_start|>") => ChatFormat::ChatMl,
            Some(t) if t.contains("<|start_header_id|>") => ChatFormat::Llama3,
            Some(_) => {
                return Err(LocalError::Unsupported("chat template (supported: ChatML, Llama 3)".into()));
            }
            None => return Err(LocalError::Format("no `tokenizer.chat_template` in the metadata".into())),
        };
        let mut eos: Vec<u32> = id("tokenizer.ggml.eos_token_id").into_iter().collect();
        let end_marks: &[&str] = match format {
            ChatFormat::ChatMl => &["<|im_end|>", "<|endoftext|>"],
            ChatFormat::Llama3 => &["<|eot_id|>", "<|end_of_text|>"],
        };
        for m in end_marks {
            if let Some(i) = tokens.iter().position(|t| t == m) {
                eos.push(i as u32);
            }
        }
        eos.sort_unstable();
        eos.dedup();
        let add_bos =
            ct.metadata.get("tokenizer.ggml.add_bos_token").and_then(|v| v.to_bool().ok()).unwrap_or(false);
        Ok(Self { inner, bytes, eos, bos: id("tokenizer.ggml.bos_token_id"), add_bos, format })
    }

    /// Token ids of `text`; control tokens written in it (`<|im_start|>`) are read as one token.
    pub fn encode(&self, text: &str) -> Result<Vec<u32>, LocalError> {
        let enc = self.inner.encode_fast(text, false).map_err(|e| LocalError::Tokenizer(e.to_string()))?;
        Ok(enc.get_ids().to_vec())
    }

    /// The text of `ids` (control tokens dropped, invalid UTF-8 replaced).
    pub fn decode(&self, ids: &[u32]) -> String {
        let bytes: Vec<u8> =
            ids.iter().filter_map(|&i| self.bytes.get(i as usize)?.as_deref()).flatten().copied().collect();
        String::from_utf8_lossy(&bytes).into_owned()
    }

    /// Each token's bytes, by id (`None` for control tokens).
    pub fn token_bytes(&self) -> &[Option<Vec<u8>>] {
        &self.bytes
    }

    /// Vocabulary size.
    pub fn len(&self) -> usize {
        self.bytes.len()
    }

    /// Whether the vocabulary is empty (never for a loaded model).
    pub fn is_empty(&self) -> bool {
        self.bytes.is_empty()
    }

    /// Whether `id` ends an answer.
    pub fn is_eos(&self, id: u32) -> bool {
        self.eos.contains(&id)
    }

    /// The chat layout.
    pub fn format(&self) -> ChatFormat {
        self.format
    }

    /// The prompt text of `messages` followed by the assistant's header (where the answer starts),
    /// and the byte length of its static prefix: everything up to and including the header of the
    /// last message (the system part and the user header, the same for every agent of a run).
    pub fn chat_prompt(&self, messages: &[ChatMessage]) -> (String, usize) {
        let mut text = String::new();
        if self.add_bos
            && self.format == ChatFormat::ChatMl
            && let Some(b) = self.bos.and_then(|b| self.inner.id_to_token(b))
        {
            text.push_str(&b);
        }
        if self.format == ChatFormat::Llama3 {
            text.push_str("<|begin_of_text|>");
        }
        let mut prefix = 0;
        for (k, m) in messages.iter().enumerate() {
            match self.format {
                ChatFormat::ChatMl => text.push_str(&format!("<|im_start|>{}\n", m.role)),
                ChatFormat::Llama3 => {
                    text.push_str(&format!("<|start_header_id|>{}<|end_header_id|>\n\n", m.role))
                }
            }
            if k + 1 == messages.len() {
                prefix = text.len();
            }
            text.push_str(&m.content);
            text.push_str(match self.format {
                ChatFormat::ChatMl => "<|im_end|>\n",
                ChatFormat::Llama3 => "<|eot_id|>",
            });
        }
        text.push_str(match self.format {
            ChatFormat::ChatMl => "<|im_start|>assistant\n",
            ChatFormat::Llama3 => "<|start_header_id|>assistant<|end_header_id|>\n\n",
        });
        (text, prefix)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn byte_table_is_gpt2s() {
        let t = unicode_to_byte();
        assert_eq!(t.len(), 256);
        // "Ġ" is the space and "Ċ" the newline in every GPT-2-style vocabulary.
        assert_eq!(t[&'Ġ'], b' ');
        assert_eq!(t[&'Ċ'], b'\n');
        assert_eq!(t[&'a'], b'a');
    }
}
