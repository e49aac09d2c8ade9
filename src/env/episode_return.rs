//! The episode return: how the per-step rewards of an episode add up ([`EpisodeReturn`]).
//!
//! The papers report the high-level return, summed over decision steps: CIHRL's R_H of -281.56
//! for 8 UAVs over 40 decisions (its Table IV), RALLY's about -3,000 for a 1-role swarm over 20.
//! With `window-mean` (the default) each decision window of `decision_interval` steps adds the
//! mean of its per-step rewards, so a full episode's return is the per-step sum divided by the
//! interval; `step-sum` adds every step. The components are summed the same way, so the return
//! is always the weighted sum of the reported components.

use crate::math::Real;

use super::config::EpisodeReturn;
use super::reward::RewardTerms;

/// Adds up the steps of one episode under an [`EpisodeReturn`] rule.
#[derive(Clone, Debug)]
pub struct ReturnAccumulator {
    rule: EpisodeReturn,
    interval: usize,
    window_reward: Real,
    window_terms: RewardTerms,
    window_steps: usize,
    reward: Real,
    terms: RewardTerms,
}

impl ReturnAccumulator {
    /// An empty episode; windows are `interval` steps long, starting at step 0.
    pub fn new(rule: EpisodeReturn, interval: usize) -> Self {
        Self {
            rule,
            interval: interval.max(1),
            window_reward: 0.0,
            window_terms: RewardTerms::default(),
            window_steps: 0,
            reward: 0.0,
            terms: RewardTerms::default(),
        }
    }

    /// Adds one step's reward and components.
    pub fn push(&mut self, reward: Real, terms: &RewardTerms) {
        match self.rule {
            EpisodeReturn::StepSum => {
                self.reward += reward;
                self.terms.add(terms);
            }
            EpisodeReturn::WindowMean => {
                self.window_reward += reward;
                self.window_terms.add(terms);
                self.window_steps += 1;
                if self.window_steps == self.interval {
                    self.flush();
                }
            }
        }
    }

    fn flush(&mut self) {
        if self.window_steps == 0 {
            return;
        }
        let s = 1.0 / self.window_steps as Real;
        self.reward += self.window_reward * s;
        self.terms.add(&self.window_terms.scaled(s));
        self.window_reward = 0.0;
        self.window_terms = RewardTerms::default();
        self.window_steps = 0;
    }

    /// The return and its components so far; a window still open counts with the mean of the
    /// steps it has.
    pub fn totals(&self) -> (Real, RewardTerms) {
        let mut done = self.clone();
        done.flush();
        (done.reward, done.terms)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::RewardWeights;

    fn step(k: usize) -> RewardTerms {
        RewardTerms {
            formation: 0.1 * k as Real,
            navigation: 2.0,
            completion: 0.0,
            enemy: 0.5,
            collision: 0.0,
        }
    }

    #[test]
    fn window_means_of_full_windows_equal_the_step_sum_over_the_interval() {
        let w = RewardWeights::default();
        let mut mean = ReturnAccumulator::new(EpisodeReturn::WindowMean, 50);
        let mut sum = ReturnAccumulator::new(EpisodeReturn::StepSum, 50);
        for k in 0..1000 {
            let t = step(k);
            mean.push(t.total(&w), &t);
            sum.push(t.total(&w), &t);
        }
        let (rm, tm) = mean.totals();
        let (rs, ts) = sum.totals();
        assert!((rm - rs / 50.0).abs() < 1e-9 * rs.abs());
        assert!((tm.formation - ts.formation / 50.0).abs() < 1e-9 * ts.formation);
        assert!((tm.total(&w) - rm).abs() < 1e-9 * rm.abs());
        // By hand: navigation 2 per step is 2 per window mean, 20 windows.
        assert!((tm.navigation - 40.0).abs() < 1e-12);
    }

    #[test]
    fn an_open_window_counts_with_its_own_mean() {
        let mut acc = ReturnAccumulator::new(EpisodeReturn::WindowMean, 4);
        for r in [1.0, 1.0, 1.0, 1.0, 3.0, 5.0] {
            acc.push(r, &RewardTerms::default());
        }
        // One full window (mean 1) and an open one of two steps (mean 4).
        assert_eq!(acc.totals().0, 5.0);
        acc.push(7.0, &RewardTerms::default());
        assert_eq!(acc.totals().0, 6.0);
    }
}
