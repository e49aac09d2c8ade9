//! A reusable two-variable QP on clarabel: minimise |u - u_ref|^2 subject to rows a . u <= b and
//! box bounds |u_x|, |u_y| <= bound. The only file that names clarabel.
//!
//! The row capacity is fixed at construction so the constraint matrix keeps one sparsity
//! pattern (every entry stored, unused rows 0 . u <= 1); the solver is built on the first solve
//! and afterwards only updated (`update_q`, `update_A`, `update_b`, presolve off), which is what
//! makes a solve cost ~35 us instead of ~45 us.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

use crate::math::{Real, Vec2, vec2};

/// Why a QP gave no usable answer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QpError {
    /// The rows admit no point inside the box.
    #[error("QP infeasible ({0})")]
    Infeasible(String),
    /// The solver stopped without a solution (iterations, numerics, bad data).
    #[error("QP solver failed ({0})")]
    Failed(String),
}

/// A solved QP.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QpSolution {
    /// The minimiser.
    pub u: Vec2,
    /// Solver iterations taken.
    pub iterations: u32,
}

/// The QP with its reusable buffers and solver.
pub struct Qp {
    capacity: usize,
    rows: usize,
    /// Column-major nonzeros of A ((capacity + 4) x 2): column x then column y.
    a: Vec<Real>,
    b: Vec<Real>,
    q: Vec<Real>,
    solver: Option<DefaultSolver<Real>>,
}

impl std::fmt::Debug for Qp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Qp").field("capacity", &self.capacity).field("rows", &self.rows).finish()
    }
}

impl Qp {
    /// A QP with room for `capacity` rows besides the four box rows.
    pub fn new(capacity: usize) -> Self {
        let m = capacity + 4;
        Self { capacity, rows: 0, a: vec![0.0; 2 * m], b: vec![1.0; m], q: vec![0.0; 2], solver: None }
    }

    /// Row capacity (box rows not counted).
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Rows pushed since the last [`Qp::clear`].
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Forgets all rows.
    pub fn clear(&mut self) {
        self.rows = 0;
    }

    /// Adds the row `a . u <= b`; returns false (and ignores it) when the capacity is full.
    pub fn push(&mut self, a: Vec2, b: Real) -> bool {
        if self.rows >= self.capacity {
            return false;
        }
        let m = self.capacity + 4;
        self.a[self.rows] = a.x;
        self.a[m + self.rows] = a.y;
        self.b[self.rows] = b;
        self.rows += 1;
        true
    }

    /// Solves min |u - reference|^2 over the rows and |u_x|, |u_y| <= bound.
    pub fn solve(&mut self, reference: Vec2, bound: Real) -> Result<QpSolution, QpError> {
        if !(reference.x.is_finite() && reference.y.is_finite() && bound.is_finite() && bound >= 0.0) {
            return Err(QpError::Failed("non-finite data".into()));
        }
        let m = self.capacity + 4;
        // Unused rows: 0 . u <= 1 (always slack).
        for r in self.rows..self.capacity {
            self.a[r] = 0.0;
            self.a[m + r] = 0.0;
            self.b[r] = 1.0;
        }
        let c = self.capacity;
        for (k, (ax, ay)) in [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)].into_iter().enumerate() {
            self.a[c + k] = ax;
            self.a[m + c + k] = ay;
            self.b[c + k] = bound;
        }
        if self.a.iter().chain(&self.b).any(|v| !v.is_finite()) {
            return Err(QpError::Failed("non-finite row".into()));
        }
        // 1/2 u' P u + q' u with P = 2 I, q = -2 u_ref is |u - u_ref|^2 up to a constant.
        self.q[0] = -2.0 * reference.x;
        self.q[1] = -2.0 * reference.y;
        let solver = match self.solver.as_mut() {
            Some(s) => {
                let ok =
                    s.update_q(&self.q).is_ok() && s.update_A(&self.a).is_ok() && s.update_b(&self.b).is_ok();
                if !ok {
                    return Err(QpError::Failed("data update refused".into()));
                }
                s
            }
            None => self.solver.insert(self.build()?),
        };
        solver.solve();
        let status = solver.solution.status;
        let x = &solver.solution.x;
        let iterations = solver.solution.iterations;
        match status {
            SolverStatus::Solved | SolverStatus::AlmostSolved
                if x.len() == 2 && x.iter().all(|v| v.is_finite()) =>
            {
                Ok(QpSolution { u: vec2(x[0], x[1]), iterations })
            }
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                Err(QpError::Infeasible(format!("{status:?}")))
            }
            other => Err(QpError::Failed(format!("{other:?}"))),
        }
    }

    fn build(&self) -> Result<DefaultSolver<Real>, QpError> {
        let m = self.capacity + 4;
        let p = CscMatrix::new(2, 2, vec![0, 1, 2], vec![0, 1], vec![2.0, 2.0]);
        let rowval: Vec<usize> = (0..m).chain(0..m).collect();
        let a = CscMatrix::new(m, 2, vec![0, m, 2 * m], rowval, self.a.clone());
        let settings = DefaultSettings::<Real> {
            verbose: false,
            presolve_enable: false,
            input_sparse_dropzeros: false,
            max_iter: 50,
            ..DefaultSettings::default()
        };
        let cones = [SupportedConeT::NonnegativeConeT(m)];
        DefaultSolver::new(&p, &self.q, &a, &self.b, &cones, settings)
            .map_err(|e| QpError::Failed(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unconstrained_inside_the_box_returns_the_reference() {
        let mut qp = Qp::new(4);
        let s = qp.solve(vec2(0.5, -1.0), 3.0).unwrap();
        assert!((s.u - vec2(0.5, -1.0)).norm() < 1e-6);
    }

    #[test]
    fn a_half_plane_projects_the_reference_onto_its_boundary() {
        // u_x + u_y <= 1 with reference (2, 2): projection (0.5, 0.5).
        let mut qp = Qp::new(4);
        qp.push(vec2(1.0, 1.0), 1.0);
        let s = qp.solve(vec2(2.0, 2.0), 3.0).unwrap();
        assert!((s.u - vec2(0.5, 0.5)).norm() < 1e-6, "{:?}", s.u);
        // Reused solver, new data: the box clips (5, 0) to (3, 0) and the old row is gone.
        qp.clear();
        let s = qp.solve(vec2(5.0, 0.0), 3.0).unwrap();
        assert!((s.u - vec2(3.0, 0.0)).norm() < 1e-6, "{:?}", s.u);
    }

    #[test]
    fn contradictory_rows_are_infeasible_not_a_panic() {
        let mut qp = Qp::new(4);
        qp.push(vec2(1.0, 0.0), -1.0); // u_x <= -1
        qp.push(vec2(-1.0, 0.0), -1.0); // u_x >= 1
        assert!(matches!(qp.solve(Vec2::zeros(), 3.0), Err(QpError::Infeasible(_))));
        // And the same solver still works afterwards.
        qp.clear();
        assert!(qp.solve(vec2(1.0, 1.0), 3.0).is_ok());
        assert!(qp.solve(vec2(Real::NAN, 0.0), 3.0).is_err());
    }

    #[test]
    fn capacity_is_respected() {
        let mut qp = Qp::new(1);
        assert!(qp.push(vec2(1.0, 0.0), 1.0));
        assert!(!qp.push(vec2(0.0, 1.0), 1.0));
        assert_eq!(qp.rows(), 1);
    }
}
