//! [`StageCost`]: where the `local` backend's time goes in one stage, added up over its batches:
//! the prompt tokens it computed and the ones it took from the prefix cache, the tokens fed while
//! decoding and the forward passes that fed them, and the seconds of prefill and of decoding.
//! Clock-dependent, so never part of `results.json`; `llm.json` and the lines under `rally eval`'s
//! table carry it, per stage and per round.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

/// One stage's cost, summed over batches (a batch's seconds count once, not once per call).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StageCost {
    /// Calls answered.
    pub calls: u64,
    /// Batches (forward-pass groups) the calls ran in.
    pub batches: u64,
    /// Prompt tokens computed for the calls themselves (after their cached prefix).
    pub own_prompt_tokens: u64,
    /// Prompt tokens copied from the prefix cache.
    pub cached_prompt_tokens: u64,
    /// Tokens fed after the prompt: the sampled ones and the forced parts of the answers.
    pub decoded_tokens: u64,
    /// Forward passes after the prefill (one per step of a batch).
    pub decode_steps: u64,
    /// Seconds spent on prefill (the calls' own tokens and the answers' forced openings).
    pub prefill_s: f64,
    /// Seconds spent decoding.
    pub decode_s: f64,
}

impl StageCost {
    /// Adds `o` into `self`.
    pub fn merge(&mut self, o: &StageCost) {
        self.calls += o.calls;
        self.batches += o.batches;
        self.own_prompt_tokens += o.own_prompt_tokens;
        self.cached_prompt_tokens += o.cached_prompt_tokens;
        self.decoded_tokens += o.decoded_tokens;
        self.decode_steps += o.decode_steps;
        self.prefill_s += o.prefill_s;
        self.decode_s += o.decode_s;
    }

    /// Own prompt tokens computed per second of prefill.
    pub fn prefill_tok_s(&self) -> Option<f64> {
        (self.prefill_s > 0.0).then(|| self.own_prompt_tokens as f64 / self.prefill_s)
    }

    /// One line: the stage's cost per decision round (`rounds` of them).
    pub fn render(&self, stage: &str, rounds: usize) -> String {
        let r = rounds.max(1) as f64;
        let per = |v: u64| v as f64 / r;
        let mut s = String::new();
        let _ = write!(
            s,
            "llm stage {stage} cost per round: {:.1} calls | prompt {:.0} own + {:.0} cached tokens, prefill {:.2} s",
            per(self.calls),
            per(self.own_prompt_tokens),
            per(self.cached_prompt_tokens),
            self.prefill_s / r,
        );
        if let Some(t) = self.prefill_tok_s() {
            let _ = write!(s, " ({t:.0} tok/s)");
        }
        let _ = writeln!(
            s,
            " | decode {:.0} tokens in {:.1} steps, {:.2} s",
            per(self.decoded_tokens),
            per(self.decode_steps),
            self.decode_s / r
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn costs_add_up_and_render_per_round() {
        let a = StageCost {
            calls: 8,
            batches: 1,
            own_prompt_tokens: 1000,
            cached_prompt_tokens: 4000,
            decoded_tokens: 100,
            decode_steps: 10,
            prefill_s: 4.0,
            decode_s: 1.0,
        };
        let mut b = a;
        b.merge(&a);
        assert_eq!((b.calls, b.own_prompt_tokens, b.decode_steps), (16, 2000, 20));
        assert_eq!(b.prefill_tok_s(), Some(250.0));
        let line = b.render("init", 2);
        assert!(
            line.contains("8.0 calls | prompt 1000 own + 4000 cached tokens, prefill 4.00 s (250 tok/s)"),
            "{line}"
        );
        assert!(line.contains("decode 100 tokens in 10.0 steps, 1.00 s"), "{line}");
        assert_eq!(StageCost::default().prefill_tok_s(), None);
    }
}
