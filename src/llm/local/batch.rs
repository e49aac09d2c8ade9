//! Lockstep batching: the calls of one stage share the prefix, so their sequences can sit in the
//! rows of one batch at the same positions. Candle's quantised llama keeps one KV cache with one
//! position for the whole batch (no per-row lengths, no padding mask), so every row feeds exactly
//! one token per forward pass: its next prompt token while it has some, then its sampled tokens.
//! A row that finishes early keeps feeding padding until the longest row is done.

use std::collections::VecDeque;
use std::time::Instant;

use crate::rng::Rng;

use super::LocalError;
use super::engine::{Generation, LocalEngine, Request};

impl LocalEngine {
    /// Answers `reqs` in one lockstep batch (falls back to one after another when their prompts do
    /// not share a cached prefix). `rngs[i]` samples call i.
    pub fn generate_batch(
        &self,
        reqs: &[Request<'_>],
        rngs: &mut [Rng],
    ) -> Result<Vec<Generation>, LocalError> {
        debug_assert_eq!(reqs.len(), rngs.len());
        let t0 = Instant::now();
        let prompts = reqs.iter().map(|r| self.prompt(r.messages)).collect::<Result<Vec<_>, _>>()?;
        let p = prompts.first().map_or(0, |x| x.1);
        let shared = p > 0 && prompts.iter().all(|(ids, k)| *k == p && ids[..p] == prompts[0].0[..p]);
        if reqs.len() < 2 || !shared {
            return reqs.iter().zip(rngs.iter_mut()).map(|(r, g)| self.generate(r, g)).collect();
        }
        let device = self.model().device();
        let pad = prompts[0].0[0];
        let mut s = self.prefixed(&prompts[0].0[..p], reqs.len())?;
        let mut pending: Vec<VecDeque<u32>> =
            prompts.iter().map(|(ids, _)| ids[p..].iter().copied().collect()).collect();
        let mut decodes: Vec<_> = reqs.iter().map(|r| self.decode(r)).collect();
        let mut done = vec![false; reqs.len()];
        let mut prompt_s = vec![0.0; reqs.len()];
        while done.iter().any(|d| !d) {
            if s.len() + 1 >= self.config().context {
                for d in decodes.iter_mut().filter(|d| d.finish.is_none()) {
                    d.finish = Some("length");
                }
                break;
            }
            let rows: Vec<Vec<u32>> =
                pending.iter_mut().map(|q| vec![q.pop_front().unwrap_or(pad)]).collect();
            let logits = s.feed_rows(&rows, device)?;
            for i in 0..reqs.len() {
                if done[i] || !pending[i].is_empty() {
                    continue;
                }
                if decodes[i].tokens.is_empty() && prompt_s[i] == 0.0 {
                    prompt_s[i] = t0.elapsed().as_secs_f64();
                }
                match self.step(&mut decodes[i], &logits[i], &mut rngs[i])? {
                    Some(feed) => pending[i].extend(feed),
                    None => done[i] = true,
                }
            }
        }
        let total = t0.elapsed().as_secs_f64();
        let tok = self.model().tokenizer();
        Ok(decodes
            .into_iter()
            .zip(prompts)
            .zip(prompt_s)
            .map(|((d, (ids, _)), ps)| Generation {
                text: tok.decode(&d.tokens),
                finish: d.finish.unwrap_or("length"),
                tokens: d.tokens,
                prompt_tokens: ids.len(),
                cached_tokens: p,
                prompt_s: ps,
                gen_s: total - ps,
            })
            .collect())
    }
}
