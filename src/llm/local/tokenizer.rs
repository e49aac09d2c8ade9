//! The vocabulary as the engine uses it ([`TokenTable`]: each token's bytes, for decoding and for
//! the logit mask, and the tokens that end an answer) and the chat layout of a model's template
//! ([`ChatFormat`], [`chat_prompt`]). The token ids themselves come from llama.cpp's tokenizer
//! (`model.rs`), so they are llama.cpp's by construction.

use crate::llm::ChatMessage;

/// How a chat is laid out in tokens, read from the file's chat template.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ChatFormat {
    /// `<|im_start|>role\n...<|im_end|>\n` (SmolLM2, Qwen2).
    ChatMl,
    /// `<|start_header_id|>role<|end_header_id|>\n\n...<|eot_id|>` (Llama 3).
    Llama3,
}

/// Each token's bytes and the end-of-answer tokens of one model.
#[derive(Clone, Debug, Default)]
pub struct TokenTable {
    /// Each token's bytes; `None` for control tokens (never text, never allowed by the mask).
    bytes: Vec<Option<Vec<u8>>>,
    /// Tokens that end an answer (llama.cpp's end-of-generation set), sorted.
    ends: Vec<u32>,
}

impl TokenTable {
    /// The table of `bytes` (by id) with the end tokens `ends`.
    pub fn new(bytes: Vec<Option<Vec<u8>>>, mut ends: Vec<u32>) -> Self {
        ends.sort_unstable();
        ends.dedup();
        Self { bytes, ends }
    }

    /// The text of `ids` (control tokens dropped, invalid UTF-8 replaced).
    pub fn decode(&self, ids: &[u32]) -> String {
        let bytes: Vec<u8> =
            ids.iter().filter_map(|&i| self.bytes.get(i as usize)?.as_deref()).flatten().copied().collect();
        String::from_utf8_lossy(&bytes).into_owned()
    }

    /// The bytes of `ids` joined; `None` if one of them is a control token.
    pub fn bytes_of(&self, ids: &[u32]) -> Option<Vec<u8>> {
        let mut out = Vec::new();
        for &i in ids {
            out.extend_from_slice(self.bytes.get(i as usize)?.as_deref()?);
        }
        Some(out)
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
    pub fn is_end(&self, id: u32) -> bool {
        self.ends.binary_search(&id).is_ok()
    }
}

/// The prompt text of `messages` in `format` followed by the assistant's header (where the
/// answer starts), and the byte length of its static prefix: everything up to and including the
/// header of the last message (the system part and the user header, the same for every agent of
/// a run) and the last message's fixed part. A BOS token, when the model wants one, is the
/// engine's to add.
pub fn chat_prompt(format: ChatFormat, messages: &[ChatMessage]) -> (String, usize) {
    let mut text = String::new();
    let mut prefix = 0;
    for (k, m) in messages.iter().enumerate() {
        match format {
            ChatFormat::ChatMl => text.push_str(&format!("<|im_start|>{}\n", m.role)),
            ChatFormat::Llama3 => {
                text.push_str(&format!("<|start_header_id|>{}<|end_header_id|>\n\n", m.role))
            }
        }
        if k + 1 == messages.len() {
            prefix = text.len() + m.fixed.min(m.content.len());
        }
        text.push_str(&m.content);
        text.push_str(match format {
            ChatFormat::ChatMl => "<|im_end|>\n",
            ChatFormat::Llama3 => "<|eot_id|>",
        });
    }
    text.push_str(match format {
        ChatFormat::ChatMl => "<|im_start|>assistant\n",
        ChatFormat::Llama3 => "<|start_header_id|>assistant<|end_header_id|>\n\n",
    });
    (text, prefix)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg(role: &'static str, content: &str) -> ChatMessage {
        ChatMessage::new(role, content)
    }

    #[test]
    fn chatml_layout_and_its_static_prefix() {
        let (text, p) = chat_prompt(ChatFormat::ChatMl, &[msg("system", "S"), msg("user", "U")]);
        assert_eq!(
            text,
            "<|im_start|>system\nS<|im_end|>\n<|im_start|>user\nU<|im_end|>\n<|im_start|>assistant\n"
        );
        assert_eq!(&text[..p], "<|im_start|>system\nS<|im_end|>\n<|im_start|>user\n");
        let user = ChatMessage { fixed: 5, ..msg("user", "Rule\nYou are UAV 3") };
        let (text, p) = chat_prompt(ChatFormat::ChatMl, &[msg("system", "S"), user]);
        assert!(text[..p].ends_with("<|im_start|>user\nRule\n"), "{text:?}");
        let (l3, p3) = chat_prompt(ChatFormat::Llama3, &[msg("user", "U")]);
        assert_eq!(&l3[..p3], "<|start_header_id|>user<|end_header_id|>\n\n");
        assert!(l3.ends_with("U<|eot_id|><|start_header_id|>assistant<|end_header_id|>\n\n"));
    }

    #[test]
    fn table_decodes_bytes_and_skips_control_tokens() {
        let t = TokenTable::new(
            vec![Some(b"I".to_vec()), Some(b" go".to_vec()), None, Some(vec![0xE2, 0x82]), Some(vec![0xAC])],
            vec![2, 2],
        );
        assert_eq!(t.decode(&[0, 1, 2]), "I go");
        // A character split across two tokens decodes whole once both are there.
        assert_eq!(t.decode(&[3, 4]), "\u{20AC}");
        assert_eq!(t.bytes_of(&[0, 1]), Some(b"I go".to_vec()));
        assert_eq!(t.bytes_of(&[0, 2]), None);
        assert!(t.is_end(2) && !t.is_end(0));
        assert_eq!(t.len(), 5);
    }
}
