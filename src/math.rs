//! 2D vector aliases over nalgebra, the few geometric helpers every layer shares, and the numeric
//! ones of every table and summary (the mean, the one quantile definition).
//!
//! Rank 0: uses nalgebra only. The simulation works in `f64` metres, seconds and radians throughout.

/// Scalar type of the whole simulation.
pub type Real = f64;
/// A 2D vector (positions in m, velocities in m/s, accelerations in m/s^2).
pub type Vec2 = nalgebra::Vector2<Real>;

/// Shorthand constructor for a [`Vec2`].
#[inline]
pub fn vec2(x: Real, y: Real) -> Vec2 {
    Vec2::new(x, y)
}

/// Returns `v` scaled down so that its norm is at most `max` (unchanged when already shorter).
#[inline]
pub fn clamp_norm(v: Vec2, max: Real) -> Vec2 {
    let n2 = v.norm_squared();
    if n2 > max * max && n2 > 0.0 { v * (max / n2.sqrt()) } else { v }
}

/// Unit vector along `v`, or zero when `v` is (numerically) zero.
#[inline]
pub fn unit_or_zero(v: Vec2) -> Vec2 {
    let n = v.norm();
    if n > 1e-12 { v / n } else { Vec2::zeros() }
}

/// Centroid of a set of points, or `None` for an empty set.
pub fn centroid(points: impl IntoIterator<Item = Vec2>) -> Option<Vec2> {
    let mut sum = Vec2::zeros();
    let mut n = 0usize;
    for p in points {
        sum += p;
        n += 1;
    }
    (n > 0).then(|| sum / n as Real)
}

/// Vertex `k` of the regular `m`-gon of radius `r` centred at the origin, first vertex at +y.
///
/// `m = 1` is the centre itself; `m = 2` is a diameter along the y axis.
#[inline]
pub fn polygon_vertex(m: usize, k: usize, r: Real) -> Vec2 {
    if m <= 1 {
        return Vec2::zeros();
    }
    let a = std::f64::consts::FRAC_PI_2 + std::f64::consts::TAU * k as Real / m as Real;
    vec2(r * a.cos(), r * a.sin())
}

/// Symmetric Hausdorff distance between two finite point sets (0 when either is empty).
pub fn hausdorff(a: &[Vec2], b: &[Vec2]) -> Real {
    if a.is_empty() || b.is_empty() {
        return 0.0;
    }
    let directed = |x: &[Vec2], y: &[Vec2]| {
        x.iter()
            .map(|p| y.iter().map(|q| (p - q).norm()).fold(Real::INFINITY, Real::min))
            .fold(0.0, Real::max)
    };
    directed(a, b).max(directed(b, a))
}

/// The mean of `v`, `None` when empty.
pub fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// The `p` quantile of sorted values, interpolating linearly between order statistics (Hyndman &
/// Fan type 7, numpy's and R's default: the one every table of medians, quartiles and p95s uses);
/// NaN if empty.
pub fn quantile(sorted: &[f64], p: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        n => {
            let h = (n - 1) as f64 * p.clamp(0.0, 1.0);
            let lo = h.floor() as usize;
            let hi = (lo + 1).min(n - 1);
            sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
        }
    }
}

/// The [`quantile`] `p` of unsorted values, `None` when empty.
pub fn quantile_of(v: &[f64], p: f64) -> Option<f64> {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    (!s.is_empty()).then(|| quantile(&s, p))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clamp_norm_keeps_direction_and_caps_length() {
        let v = clamp_norm(vec2(3.0, 4.0), 1.0);
        assert!((v.norm() - 1.0).abs() < 1e-12);
        assert!((v.x - 0.6).abs() < 1e-12 && (v.y - 0.8).abs() < 1e-12);
        assert_eq!(clamp_norm(vec2(0.1, 0.0), 1.0), vec2(0.1, 0.0));
    }

    #[test]
    fn hausdorff_of_shifted_square_is_the_shift() {
        let a = [vec2(0.0, 0.0), vec2(1.0, 0.0), vec2(0.0, 1.0), vec2(1.0, 1.0)];
        let b: Vec<Vec2> = a.iter().map(|p| p + vec2(0.25, 0.0)).collect();
        assert!((hausdorff(&a, &b) - 0.25).abs() < 1e-12);
        assert_eq!(hausdorff(&a, &a), 0.0);
    }

    #[test]
    fn polygon_vertices_lie_on_the_circle_and_sum_to_zero() {
        for m in 3..=8 {
            let vs: Vec<Vec2> = (0..m).map(|k| polygon_vertex(m, k, 0.8)).collect();
            for v in &vs {
                assert!((v.norm() - 0.8).abs() < 1e-12);
            }
            assert!(centroid(vs.iter().copied()).unwrap().norm() < 1e-12);
        }
    }

    #[test]
    fn quantiles_match_numpy_type_7() {
        // numpy.percentile([1, 2, 3, 4], [25, 50, 75]) = [1.75, 2.5, 3.25].
        let x = [1.0, 2.0, 3.0, 4.0];
        assert_eq!((quantile(&x, 0.25), quantile(&x, 0.5), quantile(&x, 0.75)), (1.75, 2.5, 3.25));
        assert_eq!(quantile(&[7.0], 0.3), 7.0);
        assert!(quantile(&[], 0.5).is_nan());
        // numpy.percentile([5, 1, 4, 2, 3], 95) = 4.8, unsorted input sorted first.
        assert!((quantile_of(&[5.0, 1.0, 4.0, 2.0, 3.0], 0.95).unwrap() - 4.8).abs() < 1e-12);
        assert_eq!(quantile_of(&[], 0.5), None);
        assert_eq!(mean(&[1.0, 2.0, 6.0]), Some(3.0));
        assert_eq!(mean(&[]), None);
    }
}
