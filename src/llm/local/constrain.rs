//! Constrained decoding: the legal answers of a [`Shape`] as a small byte automaton ([`Grammar`]:
//! literals, a choice among the points of G or the role names, a bounded free-text span), and the
//! token mask it implies: a token is allowed when all of its bytes can be read from the current
//! state. Answers decoded under the mask always parse to a goal of G.

use crate::llm::Shape;
use crate::math::Vec2;
use crate::reason::format_point;

/// One piece of an answer.
#[derive(Clone, Debug, PartialEq)]
enum Piece {
    /// Exactly these bytes.
    Lit(Vec<u8>),
    /// One of these byte strings.
    Alt(Vec<Vec<u8>>),
    /// 1 to `max` bytes: the first a letter, the rest letters, spaces, `'` or `-` (the priority).
    Free { max: u16 },
}

/// Where a reading is: piece, alternative (for [`Piece::Alt`]) and bytes read within it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
struct Thread {
    piece: u16,
    alt: u16,
    off: u16,
}

/// The automaton of the legal answers of one call.
#[derive(Clone, Debug, PartialEq)]
pub struct Grammar {
    pieces: Vec<Piece>,
}

/// The state of a [`Grammar`] reading: the threads still alive (a small set, sorted).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct State(Vec<Thread>);

fn priority_first(b: u8) -> bool {
    b.is_ascii_alphabetic()
}

fn priority_rest(b: u8) -> bool {
    b.is_ascii_alphabetic() || b == b' ' || b == b'\'' || b == b'-'
}

impl Grammar {
    /// The legal answers of `shape` with points of `grid` (the same language as [`Shape::gbnf`]).
    pub fn new(shape: &Shape, grid: &[Vec2]) -> Self {
        let lit = |s: &str| Piece::Lit(s.as_bytes().to_vec());
        let points = || Piece::Alt(grid.iter().map(|&p| format_point(p).into_bytes()).collect());
        let pieces = match shape {
            Shape::Intent { roles } => {
                let mut v = Vec::new();
                if !roles.is_empty() {
                    v.push(lit("My role is "));
                    v.push(Piece::Alt(roles.iter().map(|r| r.name().as_bytes().to_vec()).collect()));
                    v.push(lit(". "));
                }
                v.extend([
                    lit("My priority is "),
                    Piece::Free { max: 49 },
                    lit(", next target point is "),
                    points(),
                ]);
                v
            }
            Shape::Recommend => vec![lit("I recommend going to target "), points()],
            Shape::Lines(n) => {
                (0..*n).flat_map(|k| [lit(&format!("UAV {k}: ")), points(), lit("\n")]).collect()
            }
        };
        Self { pieces }
    }

    fn end(&self) -> u16 {
        self.pieces.len() as u16
    }

    /// Adds `t` and every thread it stands for without reading a byte.
    fn settle(&self, t: Thread, out: &mut Vec<Thread>) {
        let Some(piece) = self.pieces.get(t.piece as usize) else {
            out.push(Thread { piece: self.end(), alt: 0, off: 0 });
            return;
        };
        let next = self.entry(t.piece + 1);
        match piece {
            Piece::Lit(s) if t.off as usize == s.len() => self.settle(next, out),
            Piece::Alt(alts) if t.alt == u16::MAX => {
                for k in 0..alts.len() {
                    self.settle(Thread { alt: k as u16, ..t }, out);
                }
            }
            Piece::Alt(alts) if t.off as usize == alts[t.alt as usize].len() => self.settle(next, out),
            Piece::Free { .. } if t.off >= 1 => {
                out.push(t);
                self.settle(next, out);
            }
            _ => out.push(t),
        }
    }

    fn entry(&self, piece: u16) -> Thread {
        let alt = if matches!(self.pieces.get(piece as usize), Some(Piece::Alt(_))) { u16::MAX } else { 0 };
        Thread { piece, alt, off: 0 }
    }

    /// The state before any byte.
    pub fn start(&self) -> State {
        let mut v = Vec::new();
        self.settle(self.entry(0), &mut v);
        v.sort_unstable();
        v.dedup();
        State(v)
    }

    /// The state after reading `bytes` from `state`; `None` when they cannot be read.
    pub fn advance(&self, state: &State, bytes: &[u8]) -> Option<State> {
        let mut cur = state.0.clone();
        let mut next = Vec::with_capacity(cur.len());
        for &b in bytes {
            next.clear();
            for t in &cur {
                let Some(piece) = self.pieces.get(t.piece as usize) else { continue };
                let ok = match piece {
                    Piece::Lit(s) => s.get(t.off as usize) == Some(&b),
                    Piece::Alt(alts) => alts[t.alt as usize].get(t.off as usize) == Some(&b),
                    Piece::Free { max } => {
                        t.off < *max && if t.off == 0 { priority_first(b) } else { priority_rest(b) }
                    }
                };
                if ok {
                    self.settle(Thread { off: t.off + 1, ..*t }, &mut next);
                }
            }
            if next.is_empty() {
                return None;
            }
            next.sort_unstable();
            next.dedup();
            std::mem::swap(&mut cur, &mut next);
        }
        Some(State(cur))
    }

    /// Whether the answer is complete in `state` (nothing more may follow).
    pub fn is_done(&self, state: &State) -> bool {
        state.0.iter().any(|t| t.piece == self.end())
    }

    /// The bytes that may come next from `state` (a 256-bit set), to skip most tokens at once.
    pub fn first_bytes(&self, state: &State) -> [bool; 256] {
        let mut set = [false; 256];
        for b in 0..=255u8 {
            set[b as usize] = self.advance(state, &[b]).is_some();
        }
        set
    }

    /// The bytes every legal continuation of `state` starts with: read while exactly one byte
    /// may come next and the answer is not complete (the literal parts of the sentence, and what
    /// the remaining points or role names have in common). The engine feeds them without asking
    /// the model.
    pub fn forced(&self, state: &State) -> Vec<u8> {
        let mut out = Vec::new();
        let mut s = state.clone();
        while !self.is_done(&s) {
            let first = self.first_bytes(&s);
            let mut next = (0..=255u8).filter(|&b| first[b as usize]);
            let (Some(b), None) = (next.next(), next.next()) else { break };
            let Some(after) = self.advance(&s, &[b]) else { break };
            out.push(b);
            s = after;
        }
        out
    }

    /// Token ids allowed in `state`: those whose bytes can all be read. `tokens[i]` is token i's
    /// bytes, `None` for control tokens (never allowed).
    pub fn allowed(&self, state: &State, tokens: &[Option<Vec<u8>>]) -> Vec<u32> {
        let first = self.first_bytes(state);
        tokens
            .iter()
            .enumerate()
            .filter(|(_, t)| match t {
                Some(b) if !b.is_empty() && first[b[0] as usize] => self.advance(state, b).is_some(),
                _ => false,
            })
            .map(|(i, _)| i as u32)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::decision::Role;
    use crate::math::vec2;
    use crate::reason::sentence::{parse_intent, parse_recommendation};

    fn grid() -> Vec<Vec2> {
        [-8.0, 0.0, 8.0].iter().flat_map(|&x| [-8.0, 0.0, 8.0].map(move |y| vec2(x, y))).collect()
    }

    fn reads(g: &Grammar, text: &str) -> Option<State> {
        g.advance(&g.start(), text.as_bytes())
    }

    #[test]
    fn legal_sentences_read_to_the_end_and_others_do_not() {
        let g = Grammar::new(&Shape::Intent { roles: Vec::new() }, &grid());
        let s = reads(&g, "My priority is urgency, next target point is [8, -8]").unwrap();
        assert!(g.is_done(&s));
        // The priority may hold spaces; reading stops nowhere short of the point.
        let s = reads(&g, "My priority is high urgency, next target point is [0, ").unwrap();
        assert!(!g.is_done(&s));
        assert!(reads(&g, "My priority is urgency, next target point is [4, 4]").is_none());
        assert!(reads(&g, "My priority is , next").is_none(), "an empty priority is not legal");
        assert!(reads(&g, "my priority").is_none());
        let r = Grammar::new(&Shape::Recommend, &grid());
        assert!(g.is_done(&reads(&g, "My priority is a, next target point is [0, 0]").unwrap()));
        assert!(r.is_done(&reads(&r, "I recommend going to target [-8, 8]").unwrap()));
        assert!(reads(&r, "I recommend going to target [-8, 8]]").is_none(), "nothing after the point");
    }

    #[test]
    fn priority_span_is_bounded_at_49_bytes() {
        let g = Grammar::new(&Shape::Intent { roles: Vec::new() }, &grid());
        let ok = format!("My priority is {}", "a".repeat(49));
        let s = reads(&g, &ok).unwrap();
        assert!(g.advance(&s, b"a").is_none());
        assert!(g.advance(&s, b", next").is_some());
    }

    #[test]
    fn roles_and_lines_shapes() {
        let g = Grammar::new(&Shape::Intent { roles: vec![Role::Commander, Role::Executor] }, &grid());
        let text = "My role is Executor. My priority is safety, next target point is [0, 8]";
        assert!(g.is_done(&reads(&g, text).unwrap()));
        assert!(reads(&g, "My role is Coordinator").is_none());
        let l = Grammar::new(&Shape::Lines(2), &grid());
        assert!(l.is_done(&reads(&l, "UAV 0: [8, 8]\nUAV 1: [0, -8]\n").unwrap()));
        assert!(!l.is_done(&reads(&l, "UAV 0: [8, 8]\n").unwrap()));
    }

    #[test]
    fn forced_bytes_run_to_the_next_choice() {
        let g = Grammar::new(&Shape::Intent { roles: vec![Role::Commander, Role::Coordinator] }, &grid());
        assert_eq!(g.forced(&g.start()), b"My role is Co");
        let s = reads(&g, "My role is Coordinator").unwrap();
        assert_eq!(g.forced(&s), b". My priority is ");
        // Inside the free priority nothing is forced; after its comma the literal is.
        let s = reads(&g, "My role is Commander. My priority is safety").unwrap();
        assert_eq!(g.forced(&s), b"");
        let s = g.advance(&s, b",").unwrap();
        assert_eq!(g.forced(&s), b" next target point is [");
        // "[8" leaves "[8, -8]", "[8, 0]" and "[8, 8]": their common ", " is forced.
        let s = g.advance(&s, b" next target point is [8").unwrap();
        assert_eq!(g.forced(&s), b", ");
        let s = g.advance(&s, b", -8").unwrap();
        assert_eq!(g.forced(&s), b"]");
        assert!(g.forced(&g.advance(&s, b"]").unwrap()).is_empty(), "nothing after a complete answer");
    }

    #[test]
    fn mask_allows_tokens_that_fit_and_every_masked_walk_parses() {
        let vocab: Vec<Option<Vec<u8>>> = [
            "I",
            " recommend",
            " going",
            " to",
            " target",
            " [",
            "[",
            "-",
            "8",
            "0",
            ",",
            " ",
            "]",
            "]\n",
            "x",
        ]
        .iter()
        .map(|s| Some(s.as_bytes().to_vec()))
        .chain([None])
        .collect();
        let g = Grammar::new(&Shape::Recommend, &grid());
        assert_eq!(g.allowed(&g.start(), &vocab), vec![0]);
        // Walk by always taking the lowest allowed id: the walk must end in a legal sentence.
        let mut s = g.start();
        let mut text = String::new();
        for _ in 0..40 {
            if g.is_done(&s) {
                break;
            }
            let ids = g.allowed(&s, &vocab);
            let pick = ids[0];
            let b = vocab[pick as usize].as_ref().unwrap();
            text.push_str(std::str::from_utf8(b).unwrap());
            s = g.advance(&s, b).unwrap();
        }
        assert!(g.is_done(&s), "{text}");
        let p = parse_recommendation(&text).unwrap();
        assert!(grid().contains(&p), "{text}");
        let i = Grammar::new(&Shape::Intent { roles: Vec::new() }, &grid());
        assert!(parse_intent("My priority is x, next target point is [0, 0]").is_some());
        assert!(i.allowed(&i.start(), &vocab).is_empty(), "no token starts with \"My\"");
    }
}
