//! Picking the next token from logits: greedy at temperature 0, else temperature and nucleus
//! (top-p) sampling from a seeded generator; both optionally restricted to an allowed set (the
//! constraint's mask). Ties go to the lowest id, so greedy decoding is deterministic.

use rand::RngExt;

use crate::rng::Rng;

/// Sampling settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sampling {
    /// Temperature; 0 = greedy.
    pub temperature: f64,
    /// Nucleus mass, in (0, 1].
    pub top_p: f64,
}

/// The next token: among `allowed` (all tokens when `None`); `None` when nothing is allowed.
pub fn pick(logits: &[f32], allowed: Option<&[u32]>, s: Sampling, rng: &mut Rng) -> Option<u32> {
    let ids: Vec<u32> = match allowed {
        Some(a) => a.iter().copied().filter(|&i| (i as usize) < logits.len()).collect(),
        None => (0..logits.len() as u32).collect(),
    };
    let logit = |i: u32| logits[i as usize];
    if s.temperature <= 0.0 {
        // Lowest id among the maxima; NaN logits never win.
        return ids.iter().copied().filter(|&i| !logit(i).is_nan()).fold(None, |best: Option<u32>, i| {
            match best {
                Some(b) if logit(b) >= logit(i) => Some(b),
                _ => Some(i),
            }
        });
    }
    let max = ids.iter().map(|&i| logit(i)).filter(|l| l.is_finite()).fold(f32::NEG_INFINITY, f32::max);
    if !max.is_finite() {
        return ids.first().copied();
    }
    let mut probs: Vec<(u32, f64)> = ids
        .iter()
        .map(|&i| (i, (f64::from(logit(i) - max) / s.temperature).exp()))
        .filter(|(_, p)| *p > 0.0 && p.is_finite())
        .collect();
    probs.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    let total: f64 = probs.iter().map(|p| p.1).sum();
    let mut kept = 0.0;
    let mut n = 0;
    for (_, p) in &probs {
        kept += p;
        n += 1;
        if kept >= s.top_p * total {
            break;
        }
    }
    probs.truncate(n.max(1));
    let mut u = rng.random::<f64>() * probs.iter().map(|p| p.1).sum::<f64>();
    for &(i, p) in &probs {
        if u < p {
            return Some(i);
        }
        u -= p;
    }
    probs.last().map(|p| p.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Stream, stream};

    const GREEDY: Sampling = Sampling { temperature: 0.0, top_p: 1.0 };

    #[test]
    fn greedy_takes_the_maximum_within_the_mask_and_breaks_ties_low() {
        let mut r = stream(1, Stream::Policy);
        let l = [0.5, 3.0, 3.0, -1.0, 9.0];
        assert_eq!(pick(&l, None, GREEDY, &mut r), Some(4));
        assert_eq!(pick(&l, Some(&[0, 1, 2, 3]), GREEDY, &mut r), Some(1));
        assert_eq!(pick(&l, Some(&[3]), GREEDY, &mut r), Some(3));
        assert_eq!(pick(&l, Some(&[]), GREEDY, &mut r), None);
    }

    #[test]
    fn tiny_top_p_is_greedy_and_sampling_stays_in_the_mask() {
        let l = [1.0, 2.0, 0.0, 1.5];
        let s = Sampling { temperature: 1.0, top_p: 1e-9 };
        let mut r = stream(2, Stream::Policy);
        assert!((0..50).all(|_| pick(&l, None, s, &mut r) == Some(1)));
        let s = Sampling { temperature: 1.5, top_p: 1.0 };
        let picks: Vec<u32> = (0..200).map(|_| pick(&l, Some(&[0, 2]), s, &mut r).unwrap()).collect();
        assert!(picks.iter().all(|&p| p == 0 || p == 2));
        // exp((1-0)/1.5) = 1.95: token 0 about twice as often as token 2.
        let zeros = picks.iter().filter(|&&p| p == 0).count();
        assert!((110..170).contains(&zeros), "{zeros}");
    }

    #[test]
    fn same_seed_same_samples() {
        let l: Vec<f32> = (0..50).map(|i| (i as f32 * 0.37).sin()).collect();
        let s = Sampling { temperature: 0.8, top_p: 0.9 };
        let a: Vec<_> = (0..20).scan(stream(3, Stream::Policy), |r, _| Some(pick(&l, None, s, r))).collect();
        let b: Vec<_> = (0..20).scan(stream(3, Stream::Policy), |r, _| Some(pick(&l, None, s, r))).collect();
        assert_eq!(a, b);
    }
}
