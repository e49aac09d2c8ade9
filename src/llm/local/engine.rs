//! [`LocalEngine`]: answers chat calls with a GGUF model run by llama.cpp in this process. The
//! model and its context live on one thread of their own (a llama.cpp context borrows its model
//! and may not be shared); the engine hands that thread owned calls over a channel and waits for
//! the answers, so it can be shared by every policy of a run. Dropping the engine stops the
//! thread and frees the model.

use std::path::Path;
use std::sync::mpsc::{Receiver, Sender, channel};
use std::thread::JoinHandle;

use crate::llm::efficiency::{rss_bytes, rss_growth_mb};
use crate::llm::{ChatMessage, Footprint};
use crate::rng::Rng;

use super::LocalError;
use super::batch::{Generation, PREFIX_SLOTS, Runner};
use super::config::LocalConfig;
use super::constrain::Grammar;
use super::decode::Call;
use super::model::{Llama, load_model};
use super::sample::Sampling;
use super::tokenizer::{ChatFormat, chat_prompt};

/// What one call asks of the engine.
#[derive(Clone, Debug)]
pub struct Request<'a> {
    /// The chat messages.
    pub messages: &'a [ChatMessage],
    /// The legal answers, when constrained.
    pub grammar: Option<&'a Grammar>,
    /// Most generated tokens.
    pub max_tokens: usize,
    /// Sampling settings.
    pub sampling: Sampling,
}

impl Request<'_> {
    fn call(&self) -> Call {
        Call {
            messages: self.messages.to_vec(),
            grammar: self.grammar.cloned(),
            max_tokens: self.max_tokens,
            sampling: self.sampling,
        }
    }
}

/// The answers of a batch and the sampling streams, advanced.
type Answers = (Result<Vec<Generation>, LocalError>, Vec<Rng>);

/// Work for the engine's thread.
enum Work {
    Generate(Vec<Call>, Vec<Rng>, Sender<Answers>),
    Encode(String, Sender<Vec<u32>>),
    Decode(Vec<u32>, Sender<String>),
}

/// What the thread reports once the model is loaded.
#[derive(Clone, Debug)]
struct Loaded {
    format: ChatFormat,
    weight_bytes: u64,
    kv_bytes: u64,
    vocab: usize,
}

/// The local backend: a handle on the thread that runs the model.
pub struct LocalEngine {
    cfg: LocalConfig,
    loaded: Loaded,
    /// The process's RSS growth across the model load, in MB.
    rss_growth_mb: Option<f64>,
    work: Option<Sender<Work>>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for LocalEngine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LocalEngine").field("loaded", &self.loaded).field("cfg", &self.cfg).finish()
    }
}

/// The thread: loads, reports, then serves work until the engine is dropped.
fn serve(path: &Path, cfg: &LocalConfig, ready: Sender<Result<Loaded, LocalError>>, work: Receiver<Work>) {
    let model = match load_model(path) {
        Ok(m) => m,
        Err(e) => {
            let _ = ready.send(Err(e));
            return;
        }
    };
    let llama = match Llama::new(&model, cfg, cfg.sequences + PREFIX_SLOTS) {
        Ok(l) => l,
        Err(e) => {
            let _ = ready.send(Err(e));
            return;
        }
    };
    let loaded = Loaded {
        format: llama.format(),
        weight_bytes: llama.weight_bytes(),
        kv_bytes: llama.kv_shape().cache_bytes(cells(cfg)),
        vocab: llama.table().len(),
    };
    let mut runner = Runner::new(llama, cfg);
    if ready.send(Ok(loaded)).is_err() {
        return;
    }
    for w in work {
        match w {
            Work::Generate(calls, mut rngs, reply) => {
                let r = runner.generate(&calls, &mut rngs);
                let _ = reply.send((r, rngs));
            }
            Work::Encode(text, reply) => {
                let _ = reply.send(runner.llama().encode(&text));
            }
            Work::Decode(ids, reply) => {
                let _ = reply.send(runner.llama().table().decode(&ids));
            }
        }
    }
}

/// The KV cells of the context: one stream of `context` cells per sequence.
fn cells(cfg: &LocalConfig) -> usize {
    cfg.context * (cfg.sequences + PREFIX_SLOTS)
}

fn stopped() -> LocalError {
    LocalError::Engine("the engine's thread has stopped".into())
}

impl LocalEngine {
    /// Loads the model of `path` with the settings of `cfg` (on the engine's own thread).
    pub fn load(path: &Path, cfg: &LocalConfig) -> Result<Self, LocalError> {
        let before = rss_bytes();
        let (ready_tx, ready_rx) = channel();
        let (work_tx, work_rx) = channel();
        let (p, c) = (path.to_path_buf(), cfg.clone());
        let thread = std::thread::Builder::new()
            .name("rally-llm".into())
            .spawn(move || serve(&p, &c, ready_tx, work_rx))
            .map_err(|e| LocalError::Engine(format!("cannot start the engine's thread: {e}")))?;
        let loaded = match ready_rx.recv() {
            Ok(Ok(l)) => l,
            Ok(Err(e)) => {
                let _ = thread.join();
                return Err(e);
            }
            Err(_) => {
                let _ = thread.join();
                return Err(stopped());
            }
        };
        let rss_growth_mb = rss_growth_mb(before);
        Ok(Self { cfg: cfg.clone(), loaded, rss_growth_mb, work: Some(work_tx), thread: Some(thread) })
    }

    /// What the model holds in memory: its tensors as llama.cpp holds them, the KV cache of
    /// `(llm.local.sequences + 4) x llm.local.context` cells, and the RSS growth measured across
    /// the load.
    pub fn footprint(&self) -> Footprint {
        Footprint::new(self.loaded.weight_bytes, self.loaded.kv_bytes, cells(&self.cfg), self.rss_growth_mb)
    }

    /// The settings.
    pub fn config(&self) -> &LocalConfig {
        &self.cfg
    }

    /// Vocabulary size.
    pub fn vocab_size(&self) -> usize {
        self.loaded.vocab
    }

    /// The prompt text of `messages` in the model's chat layout (before tokenisation, no BOS).
    pub fn chat_prompt(&self, messages: &[ChatMessage]) -> String {
        chat_prompt(self.loaded.format, messages).0
    }

    fn send(&self, w: Work) -> Result<(), LocalError> {
        self.work.as_ref().ok_or_else(stopped)?.send(w).map_err(|_| stopped())
    }

    /// Token ids of `text` by llama.cpp's tokenizer (control tokens written in it read as one).
    pub fn encode(&self, text: &str) -> Result<Vec<u32>, LocalError> {
        let (tx, rx) = channel();
        self.send(Work::Encode(text.to_string(), tx))?;
        rx.recv().map_err(|_| stopped())
    }

    /// The text of `ids` (control tokens dropped).
    pub fn decode(&self, ids: &[u32]) -> Result<String, LocalError> {
        let (tx, rx) = channel();
        self.send(Work::Decode(ids.to_vec(), tx))?;
        rx.recv().map_err(|_| stopped())
    }

    /// Answers one call.
    pub fn generate(&self, req: &Request<'_>, rng: &mut Rng) -> Result<Generation, LocalError> {
        let mut g = self.generate_batch(std::slice::from_ref(req), std::slice::from_mut(rng))?;
        g.pop().ok_or_else(stopped)
    }

    /// Answers `reqs` as one batch (several of `llm.local.sequences` when there are more); `rngs[i]`
    /// samples call i and is advanced as if it had been used alone.
    pub fn generate_batch(
        &self,
        reqs: &[Request<'_>],
        rngs: &mut [Rng],
    ) -> Result<Vec<Generation>, LocalError> {
        debug_assert_eq!(reqs.len(), rngs.len());
        let (tx, rx) = channel();
        self.send(Work::Generate(reqs.iter().map(Request::call).collect(), rngs.to_vec(), tx))?;
        let (r, back) = rx.recv().map_err(|_| stopped())?;
        for (rng, b) in rngs.iter_mut().zip(back) {
            *rng = b;
        }
        r
    }
}

impl Drop for LocalEngine {
    fn drop(&mut self) {
        self.work.take();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
