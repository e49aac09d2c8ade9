//! One call being decoded ([`Decode`]): its phase (bounded free reasoning, then the answer), the
//! grammar state, the tokens so far, and the rule that picks what to feed the model next from the
//! logits after its last token. Under the constraint, the bytes the grammar forces (the literal
//! parts of the answer sentence and what the remaining choices share) are tokenised and fed in
//! one piece instead of being decoded token by token; the answer's opening literal goes in with
//! the prompt.

use crate::rng::Rng;

use super::LocalError;
use super::constrain::{Grammar, State};
use super::sample::{Sampling, pick};
use super::tokenizer::TokenTable;

/// What a call needs of the model's vocabulary.
pub(super) trait Vocab {
    /// Token bytes and end tokens.
    fn table(&self) -> &TokenTable;
    /// Token ids of `text` (no BOS).
    fn encode(&self, text: &str) -> Vec<u32>;
}

/// One call, owned (it crosses to the engine's thread).
#[derive(Clone, Debug)]
pub(super) struct Call {
    pub(super) messages: Vec<crate::llm::ChatMessage>,
    pub(super) grammar: Option<Grammar>,
    pub(super) max_tokens: usize,
    pub(super) sampling: Sampling,
}

/// A call being decoded.
pub(super) struct Decode<'c> {
    call: &'c Call,
    reasoning_tokens: usize,
    state: Option<State>,
    reasoning: bool,
    pub(super) tokens: Vec<u32>,
    pub(super) finish: Option<&'static str>,
}

impl<'c> Decode<'c> {
    /// A fresh decode of `call`; with a grammar and `reasoning_tokens` > 0 it reasons first.
    pub(super) fn new(call: &'c Call, reasoning_tokens: u32) -> Self {
        let reasoning = call.grammar.is_some() && reasoning_tokens > 0;
        Self {
            call,
            reasoning_tokens: reasoning_tokens as usize,
            state: None,
            reasoning,
            tokens: Vec::new(),
            finish: None,
        }
    }

    /// Tokens to append to the prompt: the answer's forced opening (constrained, no reasoning).
    pub(super) fn opening(&mut self, v: &impl Vocab) -> Vec<u32> {
        let Some(g) = &self.call.grammar else { return Vec::new() };
        if self.reasoning {
            return Vec::new();
        }
        self.state = Some(g.start());
        self.force(v)
    }

    /// Feeds the grammar's forced bytes from the current state: tokenised, checked to read back
    /// to those bytes, within the token budget. A trailing space is left to the model, which
    /// writes it joined to the next word. Returns the tokens (already counted as generated).
    fn force(&mut self, v: &impl Vocab) -> Vec<u32> {
        let (Some(g), Some(state)) = (&self.call.grammar, self.state.as_mut()) else { return Vec::new() };
        let mut bytes = g.forced(state);
        if bytes.last() == Some(&b' ') {
            bytes.pop();
        }
        let room = self.call.max_tokens.saturating_sub(self.tokens.len());
        let Ok(text) = std::str::from_utf8(&bytes) else { return Vec::new() };
        if text.is_empty() || room == 0 {
            return Vec::new();
        }
        let mut ids = v.encode(text);
        ids.truncate(room);
        let Some(read) = v.table().bytes_of(&ids) else { return Vec::new() };
        let Some(next) = bytes.starts_with(&read).then(|| g.advance(state, &read)).flatten() else {
            return Vec::new();
        };
        *state = next;
        self.tokens.extend(&ids);
        ids
    }

    /// The next token under the mask: greedy takes the unmasked argmax when the grammar reads it
    /// (it is then the masked argmax too), else the mask is built.
    fn constrained_pick(
        &self,
        g: &Grammar,
        state: &State,
        logits: &[f32],
        rng: &mut Rng,
        t: &TokenTable,
    ) -> Option<u32> {
        let sampling = self.call.sampling;
        if sampling.temperature <= 0.0
            && let Some(best) = pick(logits, None, sampling, rng)
            && let Some(Some(b)) = t.token_bytes().get(best as usize)
            && !b.is_empty()
            && g.advance(state, b).is_some()
        {
            return Some(best);
        }
        pick(logits, Some(&g.allowed(state, t.token_bytes())), sampling, rng)
    }

    /// The tokens to feed next given the logits after the last fed token; `None` when the call
    /// is done (its `finish` set).
    pub(super) fn step(
        &mut self,
        v: &impl Vocab,
        logits: &[f32],
        rng: &mut Rng,
    ) -> Result<Option<Vec<u32>>, LocalError> {
        let table = v.table();
        if self.tokens.len() >= self.call.max_tokens {
            self.finish = Some("length");
            return Ok(None);
        }
        let no_logits = || LocalError::Engine("no logits".into());
        let Some(grammar) = &self.call.grammar else {
            let t = pick(logits, None, self.call.sampling, rng).ok_or_else(no_logits)?;
            if table.is_end(t) {
                self.finish = Some("stop");
                return Ok(None);
            }
            self.tokens.push(t);
            return Ok(Some(vec![t]));
        };
        if self.reasoning {
            let t = pick(logits, None, self.call.sampling, rng).ok_or_else(no_logits)?;
            let text_token =
                !table.is_end(t) && table.token_bytes().get(t as usize).is_some_and(Option::is_some);
            let budget = self.tokens.len() + 1 >= self.reasoning_tokens;
            if text_token {
                self.tokens.push(t);
            }
            let ends_line = table.decode(&self.tokens).ends_with('\n');
            if !text_token || budget || ends_line {
                self.reasoning = false;
                self.state = Some(grammar.start());
                let mut feed = if text_token { vec![t] } else { Vec::new() };
                if !self.tokens.is_empty() && !ends_line && self.tokens.len() < self.call.max_tokens {
                    let nl = v.encode("\n");
                    self.tokens.extend(&nl);
                    feed.extend(nl);
                }
                feed.extend(self.force(v));
                if feed.is_empty() {
                    // Nothing to feed: decide the answer's first token from these logits.
                    return self.step(v, logits, rng);
                }
                return Ok(Some(feed));
            }
            return Ok(Some(vec![t]));
        }
        let state = self.state.get_or_insert_with(|| grammar.start()).clone();
        let t = self
            .constrained_pick(grammar, &state, logits, rng, table)
            .ok_or_else(|| LocalError::Engine("the constraint allows no token".into()))?;
        let bytes = table.token_bytes()[t as usize].as_deref().unwrap_or_default();
        let next = grammar
            .advance(&state, bytes)
            .ok_or_else(|| LocalError::Engine("mask let an illegal token through".into()))?;
        self.tokens.push(t);
        let done = grammar.is_done(&next);
        self.state = Some(next);
        if !done {
            let forced = self.force(v);
            if !self.state.as_ref().is_some_and(|s| grammar.is_done(s)) {
                return Ok(Some([vec![t], forced].concat()));
            }
        }
        self.finish = Some("grammar");
        Ok(None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::llm::Shape;
    use crate::math::vec2;
    use crate::rng::{Stream, substream};

    /// A byte-level vocabulary (token b = byte b) plus a few words, encoded longest match first,
    /// and an end token.
    struct Bytes {
        table: TokenTable,
        words: Vec<(u32, Vec<u8>)>,
    }

    const END: u32 = 300;

    impl Bytes {
        fn new() -> Self {
            let words: Vec<&str> = vec!["I", " recommend", " going", " to", " target", " [", "8", "-8"];
            let mut bytes: Vec<Option<Vec<u8>>> = (0..=255u8).map(|b| Some(vec![b])).collect();
            let mut list = Vec::new();
            for w in words {
                list.push((bytes.len() as u32, w.as_bytes().to_vec()));
                bytes.push(Some(w.as_bytes().to_vec()));
            }
            bytes.resize(END as usize, Some(b"?".to_vec()));
            bytes.push(None);
            list.sort_by_key(|(_, w)| std::cmp::Reverse(w.len()));
            Self { table: TokenTable::new(bytes, vec![END]), words: list }
        }
    }

    impl Vocab for Bytes {
        fn table(&self) -> &TokenTable {
            &self.table
        }

        fn encode(&self, text: &str) -> Vec<u32> {
            let mut rest = text.as_bytes();
            let mut out = Vec::new();
            while let Some(&b) = rest.first() {
                let (id, n) = self
                    .words
                    .iter()
                    .find(|(_, w)| rest.starts_with(w))
                    .map_or((b as u32, 1), |(i, w)| (*i, w.len()));
                out.push(id);
                rest = &rest[n..];
            }
            out
        }
    }

    /// Logits that favour `want` (every other token equal and lower).
    fn favour(want: u32) -> Vec<f32> {
        let mut l = vec![0.0; END as usize + 1];
        l[want as usize] = 5.0;
        l
    }

    /// A greedy stage-2 call with the points of `grid`.
    fn recommend(grid: &[crate::math::Vec2]) -> Call {
        Call {
            messages: Vec::new(),
            grammar: Some(Grammar::new(&Shape::Recommend, grid)),
            max_tokens: 40,
            sampling: Sampling { temperature: 0.0, top_p: 1.0 },
        }
    }

    #[test]
    fn forced_bytes_go_in_one_piece_and_the_model_decides_only_the_choices() {
        let v = Bytes::new();
        let grid: Vec<_> = [-8.0, 8.0].iter().flat_map(|&x| [-8.0, 8.0].map(move |y| vec2(x, y))).collect();
        let call = recommend(&grid);
        let mut d = Decode::new(&call, 0);
        let open = d.opening(&v);
        // "I recommend going to target [": every point starts with "[", so it is forced too.
        assert_eq!(v.table.decode(&open), "I recommend going to target [");
        assert_eq!(open.len(), 6, "{open:?}");
        let mut rng = substream(0, Stream::Policy, 0);
        let eight = v.encode("8")[0];
        let minus_eight = v.encode("-8")[0];
        // The model picks "8"; ", " is what [8, -8] and [8, 8] share: the comma is fed with it,
        // the space left for the model to join to the next word.
        let feed = d.step(&v, &favour(eight), &mut rng).unwrap().unwrap();
        assert_eq!(v.table.decode(&feed), "8,");
        // "-8" cannot follow the comma: the mask leaves the space.
        let feed = d.step(&v, &favour(minus_eight), &mut rng).unwrap().unwrap();
        assert_eq!(v.table.decode(&feed), " ");
        // Then "-8" completes "[8, -8" and the closing "]" is forced: the answer is done, nothing
        // more is fed.
        assert_eq!(d.step(&v, &favour(minus_eight), &mut rng).unwrap(), None);
        assert_eq!(d.finish, Some("grammar"));
        assert_eq!(v.table.decode(&d.tokens), "I recommend going to target [8, -8]");
    }

    #[test]
    fn greedy_takes_the_best_legal_token_when_the_best_is_illegal_and_free_text_stops_at_the_end() {
        let v = Bytes::new();
        let grid = vec![vec2(8.0, 8.0), vec2(-8.0, 8.0)];
        let call = recommend(&grid);
        let mut d = Decode::new(&call, 0);
        d.opening(&v);
        // "x" is the model's favourite but illegal; "-" (45) beats "8" (56) among the legal ones.
        let mut l = favour(b'x' as u32);
        l[45] = 3.0;
        l[56] = 2.0;
        assert_eq!(d.step(&v, &l, &mut substream(0, Stream::Policy, 0)).unwrap(), None);
        // One point left after "-": the rest is forced and the answer complete.
        assert_eq!(v.table.decode(&d.tokens), "I recommend going to target [-8, 8]");
        // Free text: the end token stops the call.
        let free = Call { grammar: None, ..call.clone() };
        let mut d = Decode::new(&free, 0);
        assert_eq!(d.step(&v, &favour(END), &mut substream(0, Stream::Policy, 0)).unwrap(), None);
        assert_eq!(d.finish, Some("stop"));
    }
}
