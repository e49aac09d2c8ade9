//! The Check score of one sample (the paper's Eq. QualityEvaluation):
//! Check = w1 [g* in G] + w2 [I* has no anomalous character] + w3 [L_min <= |I*| <= L_max]
//! + w4 [R >= tau_r]; a sample is kept when Check >= threshold.
//!
//! I* is the teacher's whole reply (its reasoning and the answer sentence that ends it: what a
//! fine-tuned model is trained to write), and |I*| its length in tokens ([`count_tokens`]).

use serde::Serialize;

use super::config::SftConfig;

/// Slack of the threshold comparison: the paper's weights sum to 0.9999999999999999 in floats.
const THRESHOLD_SLACK: f64 = 1e-9;

/// Where a token count came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum TokenSource {
    /// The completion tokens the server reported for the call (kept by the cache too).
    Server,
    /// ceil(chars / `sft.chars_per_token`), when the server reported none.
    Approx,
}

/// The four terms, the score and the verdict.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CheckResult {
    /// g* is a goal of G.
    pub goal: bool,
    /// I* holds no anomalous character.
    pub symbols: bool,
    /// |I*| is within [L_min, L_max].
    pub length: bool,
    /// R >= tau_r.
    pub reward: bool,
    /// The weighted sum.
    pub score: f64,
    /// score >= threshold.
    pub kept: bool,
}

/// Whether `c` is anomalous: in `sft.anomalous`, a control character other than newline, tab
/// and carriage return, or U+FFFD (a decoding error).
pub fn is_anomalous(cfg: &SftConfig, c: char) -> bool {
    cfg.anomalous.contains(c) || c == '\u{FFFD}' || (c.is_control() && !matches!(c, '\n' | '\t' | '\r'))
}

/// The distinct anomalous characters of `text`, in order of appearance.
pub fn anomalous_chars(cfg: &SftConfig, text: &str) -> Vec<char> {
    let mut out = Vec::new();
    for c in text.chars().filter(|&c| is_anomalous(cfg, c)) {
        if !out.contains(&c) {
            out.push(c);
        }
    }
    out
}

/// The approximate token count of `text`: ceil(chars / chars_per_token).
pub fn approx_tokens(text: &str, chars_per_token: f64) -> u32 {
    let chars = text.chars().count() as f64;
    (chars / chars_per_token.max(f64::MIN_POSITIVE)).ceil().min(u32::MAX as f64) as u32
}

/// |I*|: the server's completion tokens when it reported any, else the approximation.
pub fn count_tokens(cfg: &SftConfig, reported: u32, text: &str) -> (u32, TokenSource) {
    if reported > 0 {
        (reported, TokenSource::Server)
    } else {
        (approx_tokens(text, cfg.chars_per_token), TokenSource::Approx)
    }
}

/// Scores one sample: whether its goal is legal, its reply, |I*| and the reward that followed.
pub fn check(cfg: &SftConfig, goal_legal: bool, reply: &str, tokens: u32, reward: f64) -> CheckResult {
    let w = &cfg.weights;
    let goal = goal_legal;
    let symbols = anomalous_chars(cfg, reply).is_empty();
    let length = (cfg.tokens_min..=cfg.tokens_max).contains(&tokens);
    let reward = reward >= cfg.reward_min;
    let term = |on: bool, w: f64| if on { w } else { 0.0 };
    let score =
        term(goal, w.goal) + term(symbols, w.symbols) + term(length, w.length) + term(reward, w.reward);
    CheckResult { goal, symbols, length, reward, score, kept: score >= cfg.threshold - THRESHOLD_SLACK }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CLEAN: &str = "No enemy in sight; the nearer target wins.\nI recommend going to target [8, -8]";

    #[test]
    fn the_papers_weights_keep_a_sample_with_every_term_on() {
        // 0.45 + 0.25 + 0.2 + 0.1 is 0.9999999999999999 in floats: without slack nothing is kept.
        let cfg = SftConfig::default();
        let w = cfg.weights;
        assert!(w.goal + w.symbols + w.length + w.reward < 1.0);
        let r = check(&cfg, true, CLEAN, 300, -2000.0);
        assert!(r.goal && r.symbols && r.length && r.reward && r.kept, "{r:?}");
    }

    #[test]
    fn each_term_turns_off_alone_and_drops_the_sample() {
        let cfg = SftConfig::default();
        let cases = [
            (check(&cfg, false, CLEAN, 300, -2000.0), 0.45, "goal"),
            (check(&cfg, true, "I suggest going to target point #8, #8.", 300, -2000.0), 0.25, "symbols"),
            (check(&cfg, true, CLEAN, 199, -2000.0), 0.2, "length (short)"),
            (check(&cfg, true, CLEAN, 401, -2000.0), 0.2, "length (long)"),
            (check(&cfg, true, CLEAN, 300, -3000.5), 0.1, "reward"),
        ];
        for (r, missing, what) in cases {
            assert!(!r.kept, "{what}: {r:?}");
            assert!((r.score - (1.0 - missing)).abs() < 1e-12, "{what}: {}", r.score);
            let on = [r.goal, r.symbols, r.length, r.reward].iter().filter(|&&b| b).count();
            assert_eq!(on, 3, "{what}: exactly one term off");
        }
        // The window's edges are inside, and so is tau_r itself.
        assert!(check(&cfg, true, CLEAN, 200, -3000.0).kept);
        assert!(check(&cfg, true, CLEAN, 400, -3000.0).kept);
    }

    #[test]
    fn a_lower_threshold_keeps_samples_with_light_terms_off() {
        let cfg = SftConfig { threshold: 0.75, ..SftConfig::default() };
        // Without length and reward (0.2 + 0.1 missing): 0.7 < 0.75, dropped.
        assert!(!check(&cfg, true, CLEAN, 10, -1e6).kept);
        // Without reward only: 0.9, kept.
        assert!(check(&cfg, true, CLEAN, 300, -1e6).kept);
    }

    #[test]
    fn anomalous_characters_are_the_configured_ones_controls_and_replacement() {
        let cfg = SftConfig::default();
        assert_eq!(anomalous_chars(&cfg, "**Answer**: go #8"), vec!['*', '#']);
        assert_eq!(anomalous_chars(&cfg, "bad \u{FFFD} byte\u{7}"), vec!['\u{FFFD}', '\u{7}']);
        assert!(anomalous_chars(&cfg, "Lines,\ttabs\r\nand [8, -8] (brackets) are fine; 45 deg.").is_empty());
        let custom = SftConfig { anomalous: "!".into(), ..SftConfig::default() };
        assert_eq!(anomalous_chars(&custom, "#ok!"), vec!['!']);
    }

    #[test]
    fn tokens_come_from_the_server_else_four_chars_each() {
        let cfg = SftConfig::default();
        assert_eq!(count_tokens(&cfg, 250, "short"), (250, TokenSource::Server));
        // 9 characters at 4 per token: ceil(2.25) = 3.
        assert_eq!(count_tokens(&cfg, 0, "123456789"), (3, TokenSource::Approx));
        assert_eq!(approx_tokens("", 4.0), 0);
        // Characters, not bytes: 4 three-byte characters are one token.
        assert_eq!(approx_tokens("\u{2212}\u{2212}\u{2212}\u{2212}", 4.0), 1);
    }
}
