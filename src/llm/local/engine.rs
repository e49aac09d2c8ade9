//! [`LocalEngine`]: answers chat calls with an in-process [`LocalModel`]. The static prefix of a
//! prompt (chat header, X_task, M_CoT: everything before the user's text) is computed once and its
//! KV cache reused by every later call that starts with it; answers are decoded free or under the
//! constraint's mask, after an optional bounded reasoning span. [`LocalEngine::generate_batch`]
//! decodes several calls in lockstep, one batched forward pass per token.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Mutex;
use std::time::Instant;

use crate::llm::ChatMessage;
use crate::llm::Footprint;
use crate::llm::efficiency::{rss_bytes, rss_growth_mb};
use crate::rng::Rng;

use super::LocalError;
use super::config::LocalConfig;
use super::constrain::Grammar;
use super::model::{LocalModel, Session};
use super::sample::{Sampling, pick};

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

/// One call's result.
#[derive(Clone, Debug, PartialEq)]
pub struct Generation {
    /// The answer text (reasoning, then the answer sentence).
    pub text: String,
    /// The generated token ids.
    pub tokens: Vec<u32>,
    /// Prompt tokens.
    pub prompt_tokens: usize,
    /// Prompt tokens taken from the prefix cache (not computed).
    pub cached_tokens: usize,
    /// `stop` (end of answer), `length` (token budget) or `grammar` (answer complete).
    pub finish: &'static str,
    /// Time spent on the prompt, in s.
    pub prompt_s: f64,
    /// Time spent generating, in s.
    pub gen_s: f64,
}

/// The local backend: model, settings and the prefix cache.
pub struct LocalEngine {
    model: LocalModel,
    cfg: LocalConfig,
    /// The process's RSS growth across the model load, in MB.
    rss_growth_mb: Option<f64>,
    /// Prefix token ids (and lockstep row count) -> the session after feeding them.
    prefixes: Mutex<HashMap<(Vec<u32>, usize), Session>>,
}

impl std::fmt::Debug for LocalEngine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LocalEngine").field("model", &self.model).field("cfg", &self.cfg).finish()
    }
}

/// A sequence being decoded: phase, grammar state, generated tokens.
pub(super) struct Decode<'a> {
    req: &'a Request<'a>,
    state: Option<super::constrain::State>,
    reasoning: bool,
    pub(super) tokens: Vec<u32>,
    pub(super) finish: Option<&'static str>,
}

impl LocalEngine {
    /// Loads the model of `path` with the settings of `cfg`.
    pub fn load(path: &Path, cfg: &LocalConfig) -> Result<Self, LocalError> {
        let before = rss_bytes();
        let model = LocalModel::load(path, cfg.requantize)?;
        let rss_growth_mb = rss_growth_mb(before);
        Ok(Self { model, cfg: cfg.clone(), rss_growth_mb, prefixes: Mutex::new(HashMap::new()) })
    }

    /// What the model holds in memory: its weights as loaded, the KV cache of one sequence at
    /// `llm.local.context`, and the RSS growth measured across the load.
    pub fn footprint(&self) -> Footprint {
        let kv = self.model.kv_cache_bytes(self.cfg.context);
        Footprint::new(self.model.weight_bytes(), kv, self.cfg.context, self.rss_growth_mb)
    }

    /// The model.
    pub fn model(&self) -> &LocalModel {
        &self.model
    }

    /// The settings.
    pub fn config(&self) -> &LocalConfig {
        &self.cfg
    }

    /// Prompt token ids of `messages` and the length of their static prefix.
    pub(super) fn prompt(&self, messages: &[ChatMessage]) -> Result<(Vec<u32>, usize), LocalError> {
        let tok = self.model.tokenizer();
        let (text, prefix_bytes) = tok.chat_prompt(messages);
        let ids = tok.encode(&text)?;
        if ids.len() >= self.cfg.context {
            return Err(LocalError::Context { tokens: ids.len(), limit: self.cfg.context });
        }
        let prefix = if self.cfg.prefix_cache {
            let p = tok.encode(&text[..prefix_bytes])?;
            // Only a prefix that tokenises the same alone as within the prompt can be reused.
            if p.len() < ids.len() && ids.starts_with(&p) { p.len() } else { 0 }
        } else {
            0
        };
        Ok((ids, prefix))
    }

    /// A session holding `prefix` in `rows` lockstep rows: from the cache, else computed and cached.
    pub(super) fn prefixed(&self, prefix: &[u32], rows: usize) -> Result<Session, LocalError> {
        let key = (prefix.to_vec(), rows);
        if let Some(s) = self.prefixes.lock().unwrap_or_else(|e| e.into_inner()).get(&key) {
            return Ok(s.clone());
        }
        let mut s = self.model.session();
        if rows == 1 {
            s.feed(prefix, self.model.device())?;
        } else {
            // Candle 0.11's quantised llama cannot take a batched chunk (b > 1 rows of more than one
            // token: the last-position slice it feeds the output matmul is not contiguous), so the
            // rows' prefix goes in one position at a time; it is computed once and cached.
            for &t in prefix {
                s.feed_rows(&vec![vec![t]; rows], self.model.device())?;
            }
        }
        self.prefixes.lock().unwrap_or_else(|e| e.into_inner()).insert(key, s.clone());
        Ok(s)
    }

    fn newline(&self) -> Result<Vec<u32>, LocalError> {
        self.model.tokenizer().encode("\n")
    }

    /// The token to feed next for `d` given the logits after its last token; `None` when done.
    pub(super) fn step(
        &self,
        d: &mut Decode<'_>,
        logits: &[f32],
        rng: &mut Rng,
    ) -> Result<Option<Vec<u32>>, LocalError> {
        let tok = self.model.tokenizer();
        if d.tokens.len() >= d.req.max_tokens {
            d.finish = Some("length");
            return Ok(None);
        }
        let Some(grammar) = d.req.grammar else {
            let t = pick(logits, None, d.req.sampling, rng)
                .ok_or_else(|| LocalError::Candle("no logits".into()))?;
            if tok.is_eos(t) {
                d.finish = Some("stop");
                return Ok(None);
            }
            d.tokens.push(t);
            return Ok(Some(vec![t]));
        };
        if d.reasoning {
            let t = pick(logits, None, d.req.sampling, rng)
                .ok_or_else(|| LocalError::Candle("no logits".into()))?;
            let text_token = !tok.is_eos(t) && tok.token_bytes().get(t as usize).is_some_and(Option::is_some);
            let budget = d.tokens.len() + 1 >= self.cfg.reasoning_tokens as usize;
            if text_token {
                d.tokens.push(t);
            }
            let ends_line = tok.decode(&d.tokens).ends_with('\n');
            if !text_token || budget || ends_line {
                d.reasoning = false;
                let mut feed = if text_token { vec![t] } else { Vec::new() };
                if !d.tokens.is_empty() && !ends_line {
                    let nl = self.newline()?;
                    d.tokens.extend(&nl);
                    feed.extend(nl);
                }
                if feed.is_empty() {
                    // Nothing to feed: decide the answer's first token from these logits.
                    return self.step(d, logits, rng);
                }
                return Ok(Some(feed));
            }
            return Ok(Some(vec![t]));
        }
        let state = d.state.get_or_insert_with(|| grammar.start());
        let allowed = grammar.allowed(state, tok.token_bytes());
        let Some(t) = pick(logits, Some(&allowed), d.req.sampling, rng) else {
            return Err(LocalError::Candle("the constraint allows no token".into()));
        };
        let bytes = tok.token_bytes()[t as usize].as_deref().unwrap_or_default();
        *state = grammar
            .advance(state, bytes)
            .ok_or_else(|| LocalError::Candle("mask let an illegal token through".into()))?;
        d.tokens.push(t);
        if grammar.is_done(state) {
            d.finish = Some("grammar");
            return Ok(None);
        }
        Ok(Some(vec![t]))
    }

    pub(super) fn decode<'a>(&self, req: &'a Request<'a>) -> Decode<'a> {
        let reasoning = req.grammar.is_some() && self.cfg.reasoning_tokens > 0;
        Decode { req, state: None, reasoning, tokens: Vec::new(), finish: None }
    }

    /// Answers one call.
    pub fn generate(&self, req: &Request<'_>, rng: &mut Rng) -> Result<Generation, LocalError> {
        let device = self.model.device();
        let t0 = Instant::now();
        let (ids, prefix) = self.prompt(req.messages)?;
        let mut s = if prefix > 0 { self.prefixed(&ids[..prefix], 1)? } else { self.model.session() };
        let mut logits = s.feed(&ids[prefix..], device)?;
        let prompt_s = t0.elapsed().as_secs_f64();
        let mut d = self.decode(req);
        while let Some(feed) = self.step(&mut d, &logits, rng)? {
            if s.len() + feed.len() >= self.cfg.context {
                d.finish = Some("length");
                break;
            }
            logits = s.feed(&feed, device)?;
        }
        Ok(Generation {
            text: self.model.tokenizer().decode(&d.tokens),
            finish: d.finish.unwrap_or("length"),
            tokens: d.tokens,
            prompt_tokens: ids.len(),
            cached_tokens: prefix,
            prompt_s,
            gen_s: t0.elapsed().as_secs_f64() - prompt_s,
        })
    }
}
