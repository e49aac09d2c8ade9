//! [`Assignment`]: the Hungarian algorithm (shortest augmenting paths with potentials, O(m^3))
//! for the square minimum-cost assignment of formation slots, with its buffers kept between calls
//! so the step loop does not allocate.
//!
//! Costs are integers (the planner passes squared distances in um^2), so ties and sums are exact
//! and the result does not depend on rounding order.

/// A reusable solver of the square assignment problem.
#[derive(Clone, Debug, Default)]
pub struct Assignment {
    m: usize,
    cost: Vec<i64>,
    u: Vec<i64>,
    v: Vec<i64>,
    /// `p[j]`: 1-based row matched to 1-based column `j` (0 = none); `p[0]` is the row being added.
    p: Vec<usize>,
    way: Vec<usize>,
    minv: Vec<i64>,
    used: Vec<bool>,
}

const INF: i64 = i64::MAX / 4;

impl Assignment {
    /// An empty solver; buffers grow on first use and are kept.
    pub fn new() -> Self {
        Self::default()
    }

    /// Solves the `m x m` problem with `cost(row, col)`, minimising the total; afterwards
    /// [`Assignment::row_of_col`] gives the row matched to each column.
    // The textbook form indexes five parallel arrays by column; iterators would hide that.
    #[allow(clippy::needless_range_loop)]
    pub fn solve(&mut self, m: usize, mut cost: impl FnMut(usize, usize) -> i64) {
        self.m = m;
        self.cost.clear();
        for r in 0..m {
            for c in 0..m {
                self.cost.push(cost(r, c));
            }
        }
        for buf in [&mut self.u, &mut self.v, &mut self.minv] {
            buf.clear();
            buf.resize(m + 1, 0);
        }
        for buf in [&mut self.p, &mut self.way] {
            buf.clear();
            buf.resize(m + 1, 0);
        }
        self.used.clear();
        self.used.resize(m + 1, false);
        for i in 1..=m {
            self.p[0] = i;
            let mut j0 = 0;
            self.minv.fill(INF);
            self.used.fill(false);
            loop {
                self.used[j0] = true;
                let i0 = self.p[j0];
                let (mut delta, mut j1) = (INF, 0);
                for j in 1..=m {
                    if self.used[j] {
                        continue;
                    }
                    let cur = self.cost[(i0 - 1) * m + (j - 1)] - self.u[i0] - self.v[j];
                    if cur < self.minv[j] {
                        self.minv[j] = cur;
                        self.way[j] = j0;
                    }
                    if self.minv[j] < delta {
                        delta = self.minv[j];
                        j1 = j;
                    }
                }
                for j in 0..=m {
                    if self.used[j] {
                        self.u[self.p[j]] += delta;
                        self.v[j] -= delta;
                    } else {
                        self.minv[j] -= delta;
                    }
                }
                j0 = j1;
                if self.p[j0] == 0 {
                    break;
                }
            }
            // Augment along the path back to the virtual column 0.
            while j0 != 0 {
                let j1 = self.way[j0];
                self.p[j0] = self.p[j1];
                j0 = j1;
            }
        }
    }

    /// The row matched to column `col` by the last [`Assignment::solve`].
    pub fn row_of_col(&self, col: usize) -> usize {
        debug_assert!(col < self.m);
        self.p[col + 1] - 1
    }

    /// The total cost of the last solution.
    pub fn total(&self) -> i64 {
        (0..self.m).map(|c| self.cost[self.row_of_col(c) * self.m + c]).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;
    use rand_chacha::ChaCha8Rng;
    use rand_chacha::rand_core::SeedableRng;

    /// The minimum over all permutations, by brute force (the independent oracle).
    fn brute(m: usize, cost: &[i64]) -> i64 {
        fn go(k: usize, m: usize, cost: &[i64], used: &mut [bool], acc: i64, best: &mut i64) {
            if k == m {
                *best = (*best).min(acc);
                return;
            }
            for c in 0..m {
                if !used[c] {
                    used[c] = true;
                    go(k + 1, m, cost, used, acc + cost[k * m + c], best);
                    used[c] = false;
                }
            }
        }
        let mut best = i64::MAX;
        go(0, m, cost, &mut vec![false; m], 0, &mut best);
        best
    }

    #[test]
    fn matches_brute_force_on_random_matrices() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut a = Assignment::new();
        for trial in 0..200 {
            let m = 1 + trial % 7;
            let cost: Vec<i64> = (0..m * m).map(|_| rng.random_range(0..1000)).collect();
            a.solve(m, |r, c| cost[r * m + c]);
            let mut cols: Vec<usize> = (0..m).map(|c| a.row_of_col(c)).collect();
            assert_eq!(a.total(), brute(m, &cost), "trial {trial}: {cost:?}");
            cols.sort_unstable();
            assert_eq!(cols, (0..m).collect::<Vec<_>>(), "a permutation");
        }
    }

    #[test]
    fn by_hand_three_by_three() {
        // Rows 0, 1, 2 are cheapest at columns 2, 0, 1 (total 1 + 2 + 3).
        let cost = [9, 9, 1, 2, 9, 9, 9, 3, 9];
        let mut a = Assignment::new();
        a.solve(3, |r, c| cost[r * 3 + c]);
        assert_eq!([a.row_of_col(0), a.row_of_col(1), a.row_of_col(2)], [1, 2, 0]);
        assert_eq!(a.total(), 6);
    }
}
