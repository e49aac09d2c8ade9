//! [`Runner`]: the calls of a stage decoded as batches of llama.cpp sequences, each in a KV stream
//! of its own. The static prefix of a prompt (chat header, X_task, M_CoT) is computed once into a
//! sequence of its own and copied into every call that starts with it; the calls' own parts (and
//! the answers' forced openings) are prefilled in one batch; then each step feeds every live
//! call's next tokens in one forward pass. A stage with more calls than `llm.local.sequences` runs
//! as several batches.

use std::time::Instant;

use crate::rng::Rng;

use super::LocalError;
use super::config::LocalConfig;
use super::decode::{Call, Decode, Vocab};
use super::model::Llama;
use super::tokenizer::{TokenTable, chat_prompt};

/// Sequences that hold cached prefixes (after the call slots): stage 1 and stage 2 of each role.
pub(super) const PREFIX_SLOTS: usize = 4;

/// One call's result.
#[derive(Clone, Debug, PartialEq)]
pub struct Generation {
    /// The answer text (reasoning, then the answer sentence).
    pub text: String,
    /// The generated token ids (forced ones included).
    pub tokens: Vec<u32>,
    /// Prompt tokens.
    pub prompt_tokens: usize,
    /// Prompt tokens taken from the prefix cache (not computed for this call).
    pub cached_tokens: usize,
    /// `stop` (end of answer), `length` (token budget) or `grammar` (answer complete).
    pub finish: &'static str,
    /// Time spent on the prompt (the batch's prefill), in s.
    pub prompt_s: f64,
    /// Time spent generating (the batch's decoding), in s.
    pub gen_s: f64,
    /// Tokens fed after the prompt for this call (sampled and forced).
    pub fed_tokens: usize,
    /// Forward passes of the batch after its prefill.
    pub steps: usize,
    /// Whether this call is the first of its batch (whose times and steps it then carries for
    /// the batch; the batch's other calls repeat them).
    pub first_in_batch: bool,
}

/// A cached prefix: its tokens, its sequence, when it was last used.
struct Cached {
    ids: Vec<u32>,
    seq: usize,
    used: u64,
}

/// The engine's state on its own thread.
pub(super) struct Runner<'m> {
    llama: Llama<'m>,
    cfg: LocalConfig,
    prefixes: Vec<Cached>,
    clock: u64,
}

impl Vocab for Llama<'_> {
    fn table(&self) -> &TokenTable {
        Llama::table(self)
    }

    fn encode(&self, text: &str) -> Vec<u32> {
        Llama::encode(self, text)
    }
}

impl<'m> Runner<'m> {
    /// A runner on a loaded model.
    pub(super) fn new(llama: Llama<'m>, cfg: &LocalConfig) -> Self {
        Self { llama, cfg: cfg.clone(), prefixes: Vec::new(), clock: 0 }
    }

    /// The model.
    pub(super) fn llama(&self) -> &Llama<'m> {
        &self.llama
    }

    /// Prompt token ids of `call` and the length of their static prefix (0 without the cache).
    fn prompt(&self, call: &Call) -> Result<(Vec<u32>, usize), LocalError> {
        let (text, prefix_bytes) = chat_prompt(self.llama.format(), &call.messages);
        let bos: Vec<u32> = self.llama.bos().into_iter().collect();
        let ids = [bos.clone(), self.llama.encode(&text)].concat();
        if ids.len() >= self.cfg.context {
            return Err(LocalError::Context { tokens: ids.len(), limit: self.cfg.context });
        }
        let prefix = if self.cfg.prefix_cache {
            let p = [bos, self.llama.encode(&text[..prefix_bytes])].concat();
            // Only a prefix that tokenises the same alone as within the prompt can be reused.
            if p.len() < ids.len() && ids.starts_with(&p) { p.len() } else { 0 }
        } else {
            0
        };
        Ok((ids, prefix))
    }

    /// The sequence holding `prefix`: cached, else computed (in place of the least recently
    /// used prefix not in `keep`); `None` when every slot holds a prefix of `keep` (a batch with
    /// more distinct prefixes than slots, as with few-shot examples per agent).
    fn prefix_seq(&mut self, prefix: &[u32], keep: &[&[u32]]) -> Result<Option<usize>, LocalError> {
        self.clock += 1;
        if let Some(c) = self.prefixes.iter_mut().find(|c| c.ids == prefix) {
            c.used = self.clock;
            return Ok(Some(c.seq));
        }
        let first = self.cfg.sequences;
        let seq = match (first..first + PREFIX_SLOTS).find(|s| self.prefixes.iter().all(|c| c.seq != *s)) {
            Some(s) => s,
            None => {
                let Some(k) = (0..self.prefixes.len())
                    .filter(|&k| !keep.contains(&self.prefixes[k].ids.as_slice()))
                    .min_by_key(|&k| self.prefixes[k].used)
                else {
                    return Ok(None);
                };
                self.prefixes.swap_remove(k).seq
            }
        };
        self.llama.clear(seq)?;
        self.llama.feed(&[(seq, 0, prefix)], false)?;
        self.prefixes.push(Cached { ids: prefix.to_vec(), seq, used: self.clock });
        Ok(Some(seq))
    }

    /// Answers `calls` (`rngs[i]` samples call i) in batches of `llm.local.sequences`.
    pub(super) fn generate(
        &mut self,
        calls: &[Call],
        rngs: &mut [Rng],
    ) -> Result<Vec<Generation>, LocalError> {
        let prompts = calls.iter().map(|c| self.prompt(c)).collect::<Result<Vec<_>, _>>()?;
        let mut out = Vec::with_capacity(calls.len());
        let n = self.cfg.sequences;
        for ((c, p), r) in calls.chunks(n).zip(prompts.chunks(n)).zip(rngs.chunks_mut(n)) {
            let group = self.group(c, p, r);
            for s in 0..c.len() {
                self.llama.clear(s)?;
            }
            out.extend(group?);
        }
        Ok(out)
    }

    /// One batch: the calls sit in sequences 0..n.
    fn group(
        &mut self,
        calls: &[Call],
        prompts: &[(Vec<u32>, usize)],
        rngs: &mut [Rng],
    ) -> Result<Vec<Generation>, LocalError> {
        let t0 = Instant::now();
        let keep: Vec<&[u32]> = prompts.iter().map(|(ids, p)| &ids[..*p]).filter(|p| !p.is_empty()).collect();
        let mut decodes: Vec<Decode<'_>> =
            calls.iter().map(|c| Decode::new(c, self.cfg.reasoning_tokens)).collect();
        let mut suffixes = Vec::with_capacity(calls.len());
        // Where each call's own tokens start: after its cached prefix, or at 0 without one.
        let mut starts = Vec::with_capacity(calls.len());
        for (s, (ids, p)) in prompts.iter().enumerate() {
            self.llama.clear(s)?;
            let mut start = 0;
            if *p > 0
                && let Some(seq) = self.prefix_seq(&ids[..*p], &keep)?
            {
                self.llama.share(seq, s)?;
                start = *p;
            }
            suffixes.push([&ids[start..], &decodes[s].opening(&self.llama)[..]].concat());
            starts.push(start);
        }
        let items: Vec<(usize, usize, &[u32])> =
            suffixes.iter().enumerate().map(|(s, t)| (s, starts[s], t.as_slice())).collect();
        let mut logits = self.llama.feed(&items, true)?;
        let mut pos: Vec<usize> = starts.iter().zip(&suffixes).map(|(p, t)| p + t.len()).collect();
        let prompt_s = t0.elapsed().as_secs_f64();
        let mut fed_tokens = vec![0usize; calls.len()];
        let mut steps = 0;
        loop {
            let mut feeds: Vec<(usize, Vec<u32>)> = Vec::new();
            for (s, d) in decodes.iter_mut().enumerate() {
                let Some(l) = logits[s].take() else { continue };
                if let Some(feed) = d.step(&self.llama, &l, &mut rngs[s])? {
                    if pos[s] + feed.len() >= self.cfg.context {
                        d.finish = Some("length");
                    } else {
                        feeds.push((s, feed));
                    }
                }
            }
            if feeds.is_empty() {
                break;
            }
            let items: Vec<(usize, usize, &[u32])> =
                feeds.iter().map(|(s, f)| (*s, pos[*s], f.as_slice())).collect();
            let fed = self.llama.feed(&items, true)?;
            steps += 1;
            for ((s, f), l) in feeds.iter().zip(fed) {
                pos[*s] += f.len();
                fed_tokens[*s] += f.len();
                logits[*s] = l;
            }
        }
        let total = t0.elapsed().as_secs_f64();
        let table = self.llama.table();
        Ok(decodes
            .into_iter()
            .zip(prompts)
            .zip(starts)
            .enumerate()
            .map(|(k, ((d, (ids, _)), p))| Generation {
                text: table.decode(&d.tokens),
                finish: d.finish.unwrap_or("length"),
                tokens: d.tokens,
                prompt_tokens: ids.len(),
                cached_tokens: p,
                prompt_s,
                gen_s: total - prompt_s,
                fed_tokens: fed_tokens[k],
                steps,
                first_in_batch: k == 0,
            })
            .collect())
    }
}
