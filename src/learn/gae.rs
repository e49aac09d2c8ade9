//! Generalised advantage estimation (Schulman et al. 2016): advantages A_t and value targets
//! R_t = A_t + V(s_t) of one trajectory.

/// Advantages and returns of one trajectory of `rewards.len()` steps.
///
/// `values[t]` is V(s_t); `dones[t]` is true when the episode terminated after step t (nothing is
/// bootstrapped past it); `last_value` is V of the state after the last step (used unless the last
/// step is done; a time-limit truncation is not done, so it is bootstrapped).
/// delta_t = r_t + gamma V(s_{t+1}) (1 - done_t) - V(s_t); A_t = delta_t + gamma lambda (1 - done_t) A_{t+1}.
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    dones: &[bool],
    last_value: f32,
    gamma: f32,
    lambda: f32,
) -> (Vec<f32>, Vec<f32>) {
    let n = rewards.len();
    debug_assert!(values.len() == n && dones.len() == n);
    let mut adv = vec![0.0f32; n];
    let mut next_value = last_value;
    let mut next_adv = 0.0f32;
    for t in (0..n).rev() {
        let live = if dones[t] { 0.0 } else { 1.0 };
        let delta = rewards[t] + gamma * next_value * live - values[t];
        next_adv = delta + gamma * lambda * live * next_adv;
        adv[t] = next_adv;
        next_value = values[t];
    }
    let returns = adv.iter().zip(values).map(|(a, v)| a + v).collect();
    (adv, returns)
}

/// Fraction of the variance of `targets` that `predictions` explain: 1 - Var(y - v) / Var(y)
/// (1 is perfect, 0 is no better than a constant; NaN when the targets do not vary).
pub fn explained_variance(predictions: &[f32], targets: &[f32]) -> f64 {
    let var = |xs: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = xs.collect();
        let n = v.len().max(1) as f64;
        let m = v.iter().sum::<f64>() / n;
        v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n
    };
    let vy = var(&mut targets.iter().map(|&y| y as f64));
    let vr = var(&mut targets.iter().zip(predictions).map(|(&y, &p)| (y - p) as f64));
    if vy > 0.0 { 1.0 - vr / vy } else { f64::NAN }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f32], b: &[f32]) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() < 1e-5, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn three_step_rollout_by_hand() {
        // gamma 0.9, lambda 0.5, gamma lambda = 0.45; r = (1, 0, 2), V = (0.5, 1, 1.5), V(s_3) = 2.
        // delta_2 = 2 + 0.9 * 2 - 1.5 = 2.3         A_2 = 2.3
        // delta_1 = 0 + 0.9 * 1.5 - 1 = 0.35        A_1 = 0.35 + 0.45 * 2.3 = 1.385
        // delta_0 = 1 + 0.9 * 1 - 0.5 = 1.4         A_0 = 1.4 + 0.45 * 1.385 = 2.02325
        let (adv, ret) = gae(&[1.0, 0.0, 2.0], &[0.5, 1.0, 1.5], &[false; 3], 2.0, 0.9, 0.5);
        close(&adv, &[2.02325, 1.385, 2.3]);
        close(&ret, &[2.52325, 2.385, 3.8]);
    }

    #[test]
    fn a_terminal_step_stops_the_bootstrap() {
        // Done after step 1: delta_1 = 0 - 1 = -1, A_1 = -1, and step 2 does not flow into it.
        // delta_2 = 2 + 0.9 * 2 - 1.5 = 2.3; delta_0 = 1 + 0.9 - 0.5 = 1.4, A_0 = 1.4 - 0.45 = 0.95.
        let (adv, _) = gae(&[1.0, 0.0, 2.0], &[0.5, 1.0, 1.5], &[false, true, false], 2.0, 0.9, 0.5);
        close(&adv, &[0.95, -1.0, 2.3]);
    }

    #[test]
    fn explained_variance_of_perfect_and_constant_predictions() {
        let y = [1.0, 2.0, 3.0];
        assert!((explained_variance(&y, &y) - 1.0).abs() < 1e-12);
        assert!(explained_variance(&[2.0; 3], &y).abs() < 1e-12);
        assert!(explained_variance(&[0.0; 3], &[1.0; 3]).is_nan());
    }
}
