//! The exact two-variable QP of the safety filter without a solver: minimise |u - r|^2 subject to
//! half-planes a . u <= b and the box |u_x|, |u_y| <= bound.
//!
//! The feasible set is a convex polygon, so its point nearest to r is r itself, the projection
//! of r onto one boundary line, or a vertex where two lines cross. Every such candidate is
//! enumerated and the nearest feasible one is the minimiser: exact, allocation-free and ~10x
//! cheaper than an interior-point solve for the 2 x (rows + 4) problems the filter builds.

use crate::math::{Real, Vec2, vec2};

/// Relative slack when checking a candidate against a row (rounding in the line intersections).
const FEAS_TOL: Real = 1e-9;

/// The minimiser of |u - reference|^2 over `rows` (each `(a, b)`: a . u <= b) and the box, or
/// `None` when they admit no point (or the data is not finite).
pub fn project_2d(rows: &[(Vec2, Real)], reference: Vec2, bound: Real) -> Option<Vec2> {
    if !(reference.x.is_finite() && reference.y.is_finite() && bound.is_finite() && bound >= 0.0) {
        return None;
    }
    if rows.iter().any(|(a, b)| !(a.x.is_finite() && a.y.is_finite() && b.is_finite())) {
        return None;
    }
    let boxed = [
        (vec2(1.0, 0.0), bound),
        (vec2(-1.0, 0.0), bound),
        (vec2(0.0, 1.0), bound),
        (vec2(0.0, -1.0), bound),
    ];
    let count = rows.len() + 4;
    let row = |k: usize| if k < rows.len() { rows[k] } else { boxed[k - rows.len()] };
    let feasible = |u: Vec2| {
        (0..count).all(|k| {
            let (a, b) = row(k);
            a.dot(&u) <= b + FEAS_TOL * (1.0 + b.abs() + a.norm() * u.norm())
        })
    };
    if feasible(reference) {
        return Some(reference);
    }
    let mut best: Option<(Real, Vec2)> = None;
    let consider = |u: Vec2, best: &mut Option<(Real, Vec2)>| {
        let d = (u - reference).norm_squared();
        if best.is_none_or(|(bd, _)| d < bd) && feasible(u) {
            *best = Some((d, u));
        }
    };
    // Projections onto each violated row's line.
    for k in 0..count {
        let (a, b) = row(k);
        let aa = a.norm_squared();
        let excess = a.dot(&reference) - b;
        if aa > 0.0 && excess > 0.0 {
            consider(reference - a * (excess / aa), &mut best);
        }
    }
    // Vertices: where two boundary lines cross.
    for k in 0..count {
        let (a1, b1) = row(k);
        for l in k + 1..count {
            let (a2, b2) = row(l);
            let det = a1.x * a2.y - a1.y * a2.x;
            if det.abs() <= 1e-12 * (a1.norm() * a2.norm()).max(Real::MIN_POSITIVE) {
                continue;
            }
            let u = vec2((b1 * a2.y - b2 * a1.y) / det, (a1.x * b2 - a2.x * b1) / det);
            consider(u, &mut best);
        }
    }
    best.map(|(_, u)| u)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::Qp;
    use rand::RngExt;
    use rand_chacha::ChaCha8Rng;
    use rand_chacha::rand_core::SeedableRng;

    #[test]
    fn by_hand_cases() {
        // Inside: unchanged.
        assert_eq!(project_2d(&[], vec2(0.5, -1.0), 3.0), Some(vec2(0.5, -1.0)));
        // u_x + u_y <= 1 from (2, 2): (0.5, 0.5).
        let u = project_2d(&[(vec2(1.0, 1.0), 1.0)], vec2(2.0, 2.0), 3.0).unwrap();
        assert!((u - vec2(0.5, 0.5)).norm() < 1e-12, "{u:?}");
        // The box clips (5, 0) to (3, 0).
        assert_eq!(project_2d(&[], vec2(5.0, 0.0), 3.0), Some(vec2(3.0, 0.0)));
        // A vertex: u_x <= -1 and u_y <= -1 from (0, 0): (-1, -1).
        let u = project_2d(&[(vec2(1.0, 0.0), -1.0), (vec2(0.0, 1.0), -1.0)], Vec2::zeros(), 3.0).unwrap();
        assert!((u - vec2(-1.0, -1.0)).norm() < 1e-12, "{u:?}");
        // Contradictory rows, non-finite data: none.
        assert_eq!(project_2d(&[(vec2(1.0, 0.0), -1.0), (vec2(-1.0, 0.0), -1.0)], Vec2::zeros(), 3.0), None);
        assert_eq!(project_2d(&[], vec2(Real::NAN, 0.0), 3.0), None);
    }

    #[test]
    fn agrees_with_clarabel_on_random_problems() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut qp = Qp::new(12);
        let (mut solved, mut infeasible) = (0, 0);
        for _ in 0..300 {
            let m = rng.random_range(1..=12usize);
            let rows: Vec<(Vec2, Real)> = (0..m)
                .map(|_| {
                    let t: Real = rng.random_range(0.0..std::f64::consts::TAU);
                    (vec2(t.cos(), t.sin()), rng.random_range(-2.5..2.0))
                })
                .collect();
            let r = vec2(rng.random_range(-4.0..4.0), rng.random_range(-4.0..4.0));
            qp.clear();
            for &(a, b) in &rows {
                qp.push(a, b);
            }
            match (project_2d(&rows, r, 3.0), qp.solve(r, 3.0)) {
                (Some(u), Ok(s)) => {
                    assert!((u - s.u).norm() < 1e-5, "{u:?} vs clarabel {:?} for {rows:?} from {r:?}", s.u);
                    solved += 1;
                }
                (None, Err(_)) => infeasible += 1,
                (a, b) => panic!("exact {a:?} vs clarabel {b:?} for {rows:?} from {r:?}"),
            }
        }
        assert!(solved > 50 && infeasible > 50, "{solved} solved, {infeasible} infeasible");
    }
}
