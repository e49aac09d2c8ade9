//! [`Llama`]: a GGUF model run by llama.cpp (through `llama-cpp-2`, which builds llama.cpp from
//! source): the model, one context whose KV cache holds a stream of `llm.local.context` cells per
//! sequence (so a sequence attends to its own cells only, whatever else the batch holds), one token
//! batch, and the vocabulary as [`TokenTable`] bytes. Everything here is used from the engine's own
//! thread (`serve` in `engine.rs`, which `LocalEngine::load` starts and which drives the
//! `Runner` of `batch.rs`): a llama.cpp context borrows its model and may not be shared. The only
//! file naming `llama_cpp_2`.

use std::io::Read;
use std::num::NonZeroU32;
use std::path::Path;
use std::sync::OnceLock;

use llama_cpp_2::context::LlamaContext;
use llama_cpp_2::context::params::LlamaContextParams;
use llama_cpp_2::llama_backend::LlamaBackend;
use llama_cpp_2::llama_batch::LlamaBatch;
use llama_cpp_2::model::LlamaModel;
use llama_cpp_2::model::params::LlamaModelParams;
use llama_cpp_2::token::LlamaToken;

use super::LocalError;
use super::config::LocalConfig;
use super::footprint::KvShape;
use super::tokenizer::{ChatFormat, TokenTable};

/// llama.cpp's process-wide state: initialised once, its log silenced (errors reach the caller
/// as [`LocalError`]s).
fn backend() -> Result<&'static LlamaBackend, LocalError> {
    static BACKEND: OnceLock<Result<LlamaBackend, String>> = OnceLock::new();
    BACKEND
        .get_or_init(|| {
            let mut b = LlamaBackend::init().map_err(|e| e.to_string())?;
            b.void_logs();
            Ok(b)
        })
        .as_ref()
        .map_err(|e| LocalError::Engine(format!("llama.cpp backend: {e}")))
}

/// Loads the model file `path` (after checking that it is a GGUF file at all, so that a wrong
/// file is named as such rather than as a llama.cpp failure).
pub fn load_model(path: &Path) -> Result<LlamaModel, LocalError> {
    let io = |e: std::io::Error| LocalError::Io { path: path.display().to_string(), error: e.to_string() };
    let mut magic = [0u8; 4];
    std::fs::File::open(path).and_then(|mut f| f.read_exact(&mut magic)).map_err(io)?;
    if &magic != b"GGUF" {
        return Err(LocalError::Format("not a GGUF file (it does not start with the GGUF magic)".into()));
    }
    LlamaModel::load_from_file(backend()?, path, &LlamaModelParams::default()).map_err(|_| {
        LocalError::Unsupported(
            "model: llama.cpp could not load it (an architecture or tensor type it does not know, or a damaged file)"
                .into(),
        )
    })
}

/// A loaded model and its context. Sequence ids are `0..slots`.
pub struct Llama<'m> {
    model: &'m LlamaModel,
    ctx: LlamaContext<'m>,
    batch: LlamaBatch<'static>,
    n_batch: usize,
    table: TokenTable,
    format: ChatFormat,
    bos: Option<u32>,
    kv: KvShape,
}

/// llama.cpp's `LLAMA_FLASH_ATTN_TYPE_DISABLED` and `LLAMA_FLASH_ATTN_TYPE_ENABLED`, by `flash_attention`.
const FLASH_ATTENTION: [i32; 2] = [0, 1];

fn token(t: u32) -> LlamaToken {
    LlamaToken(t as i32)
}

impl<'m> Llama<'m> {
    /// A context on `model` with `slots` sequences of `cfg.context` KV cells each.
    pub fn new(model: &'m LlamaModel, cfg: &LocalConfig, slots: usize) -> Result<Self, LocalError> {
        let format = match model.meta_val_str("tokenizer.chat_template") {
            Ok(t) if t.contains("<|im_start|>") => ChatFormat::ChatMl,
            Ok(t) if t.contains("<|start_header_id|>") => ChatFormat::Llama3,
            Ok(_) => {
                return Err(LocalError::Unsupported("chat template (supported: ChatML, Llama 3)".into()));
            }
            Err(_) => return Err(LocalError::Format("no `tokenizer.chat_template` in the metadata".into())),
        };
        let threads = cfg.threads();
        let n_batch = 2048;
        let params = LlamaContextParams::default()
            .with_n_ctx(NonZeroU32::new((cfg.context * slots) as u32))
            .with_n_batch(n_batch as u32)
            .with_n_ubatch(512.min(n_batch) as u32)
            .with_n_seq_max(slots as u32)
            .with_n_threads(threads as i32)
            .with_n_threads_batch(threads as i32)
            // One KV stream per sequence: a sequence attends to its own cells only.
            .with_kv_unified(false)
            // Explicit, as llama.cpp's "auto" leaves it off on this CPU (`llm.local.flash_attention`).
            .with_flash_attention_policy(FLASH_ATTENTION[usize::from(cfg.flash_attention)]);
        let ctx = model
            .new_context(backend()?, params)
            .map_err(|e| LocalError::Engine(format!("llama.cpp context: {e}")))?;
        let vocab = model.vocab();
        let n = vocab.n_tokens().max(0) as u32;
        let bytes = (0..n)
            .map(|t| (!vocab.is_control(token(t))).then(|| vocab.token_to_piece(token(t), false, None)))
            .collect();
        let ends = (0..n).filter(|&t| vocab.is_eog(token(t))).collect();
        let bos = vocab.should_add_bos().then(|| vocab.bos().0 as u32);
        let heads = model.n_head().max(1) as usize;
        let kv = KvShape {
            layers: model.n_layer() as usize,
            kv_heads: model.n_head_kv() as usize,
            head_dim: model.n_embd().max(0) as usize / heads,
        };
        Ok(Self {
            model,
            ctx,
            batch: LlamaBatch::new(n_batch, 1),
            n_batch,
            table: TokenTable::new(bytes, ends),
            format,
            bos,
            kv,
        })
    }

    /// The vocabulary's bytes and end tokens.
    pub fn table(&self) -> &TokenTable {
        &self.table
    }

    /// The chat layout of the model's template.
    pub fn format(&self) -> ChatFormat {
        self.format
    }

    /// The token a prompt starts with, when the model wants one.
    pub fn bos(&self) -> Option<u32> {
        self.bos
    }

    /// What sets the KV cache's size.
    pub fn kv_shape(&self) -> KvShape {
        self.kv
    }

    /// The bytes of the model's tensors as llama.cpp holds them.
    pub fn weight_bytes(&self) -> u64 {
        self.model.size()
    }

    /// Token ids of `text`, with llama.cpp's tokenizer; control tokens written in it
    /// (`<|im_start|>`) are read as one token, and no BOS is added.
    pub fn encode(&self, text: &str) -> Vec<u32> {
        self.model.vocab().tokenize(text.as_bytes(), false, true).into_iter().map(|t| t.0 as u32).collect()
    }

    /// Drops every cell of sequence `seq`.
    pub fn clear(&mut self, seq: usize) -> Result<(), LocalError> {
        self.ctx
            .clear_kv_cache_seq(Some(seq as u32), None, None)
            .map(|_| ())
            .map_err(|e| LocalError::Engine(format!("KV cache: {e}")))
    }

    /// Gives sequence `dst` a copy of every cell of `src` (done at the next decode).
    pub fn share(&mut self, src: usize, dst: usize) -> Result<(), LocalError> {
        self.ctx
            .copy_kv_cache_seq(src as i32, dst as i32, None, None)
            .map_err(|e| LocalError::Engine(format!("KV cache: {e}")))
    }

    /// Feeds every item `(seq, first position, tokens)` and returns, per item with tokens, the
    /// logits after its last token (`None` for an empty item, or when `logits` is false). Items
    /// longer than a batch are split across llama.cpp calls; positions must continue each
    /// sequence.
    pub fn feed(
        &mut self,
        items: &[(usize, usize, &[u32])],
        logits: bool,
    ) -> Result<Vec<Option<Vec<f32>>>, LocalError> {
        let mut out: Vec<Option<Vec<f32>>> = vec![None; items.len()];
        // (item, batch index) of the outputs asked for in the current batch.
        let mut want: Vec<(usize, i32)> = Vec::new();
        for (k, &(seq, pos, toks)) in items.iter().enumerate() {
            for (j, &t) in toks.iter().enumerate() {
                if self.batch.n_tokens() as usize == self.n_batch {
                    self.run(&mut want, &mut out)?;
                }
                let last = logits && j + 1 == toks.len();
                if last {
                    want.push((k, self.batch.n_tokens()));
                }
                self.batch
                    .add(token(t), (pos + j) as i32, &[seq as i32], last)
                    .map_err(|e| LocalError::Engine(format!("batch: {e}")))?;
            }
        }
        if self.batch.n_tokens() > 0 {
            self.run(&mut want, &mut out)?;
        }
        Ok(out)
    }

    /// Decodes the batch, copies out the logits of `want` and empties both.
    fn run(&mut self, want: &mut Vec<(usize, i32)>, out: &mut [Option<Vec<f32>>]) -> Result<(), LocalError> {
        let r = self.ctx.decode(&mut self.batch);
        self.batch.clear();
        r.map_err(|e| LocalError::Engine(format!("llama.cpp decode: {e}")))?;
        for (k, i) in want.drain(..) {
            out[k] = Some(self.ctx.get_logits_ith(i).to_vec());
        }
        Ok(())
    }
}
