//! [`SafetyFilter`]: the CBF-QP that sits between the nominal formation command and the dynamics.
//!
//! For each agent it minimises |u - u_nom|^2 subject to second-order (exponential) control
//! barrier constraints h'' + k1 h' + k0 h >= 0 for the damped double integrator
//! p'' = u - gamma v (gamma = damping / dt), one row per obstacle, wall, neighbour and the seen
//! pursuer whose gap h is below `range`, and |u_x|, |u_y| <= a_max. A neighbour pair shares the
//! required relative acceleration half and half. The nominal command is checked against the rows
//! first; when one is violated, the projection onto the most violated row is tried (it is the
//! optimum whenever it satisfies the rest), and the QP is solved only when it does not: exactly
//! by enumerating the polygon's edges and vertices (`qp2d.rs`, the default) or by clarabel
//! (`safety.solver = "clarabel"`). A failed or infeasible solve, or a non-finite nominal command,
//! brakes (u = -k v, boxed) and is counted; nothing here panics.

use serde::{Deserialize, Serialize};

use crate::math::{Real, Vec2, vec2};
use crate::world::World;

use super::qp::Qp;
use super::qp2d::project_2d;
use crate::check::{Check, config_section};

/// Which solver the safety filter's QP uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum QpSolver {
    /// Exact enumeration of the feasible polygon's edges and vertices (no allocation, ~10x faster).
    #[default]
    Exact,
    /// clarabel's interior-point method (the reference; allocates a little per solve).
    Clarabel,
}

config_section! {
    /// The `[safety]` section.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct SafetyConfig {
        /// Whether the filter runs (false = nominal commands go straight to the dynamics).
        pub enabled: bool = true,
        /// Constraints are added for bodies whose free gap is below this, in m.
        pub range: Real = 2.0 => non_negative,
        /// Extra clearance the barriers keep beyond touching, in m. The default: the alert distance
        /// where the collision penalty K starts (CIHRL Eq. 22), so a filtered agent pays none.
        pub margin: Real = 0.5 => non_negative,
        /// Barrier gain k0 on h, in 1/s^2 (k0 = lambda^2 puts both poles at -lambda).
        pub k0: Real = 4.0 => non_negative,
        /// Barrier gain k1 on h', in 1/s (k1 = 2 lambda).
        pub k1: Real = 4.0 => non_negative,
        /// Whether the seen pursuer is a barrier too (best effort: its acceleration is unknown).
        pub avoid_pursuer: bool = true,
        /// Braking gain of the fallback u = -k v, in 1/s.
        pub brake_gain: Real = 3.0 => non_negative,
        /// Most barrier rows per agent (the closest are kept).
        pub max_rows: usize = 24 => int_in(1, 1024),
        /// |u - u_nom| above this counts as an intervention, in m/s^2.
        pub intervention_eps: Real = 1e-6 => non_negative,
        /// The QP solver: `exact` (default) or `clarabel`; both give the same minimiser to ~1e-6.
        pub solver: QpSolver = QpSolver::Exact,
    }
}

/// Counters of the filter over an episode.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SafetyStats {
    /// Agent-steps filtered.
    pub calls: usize,
    /// Agent-steps where the nominal command violated a row and projecting it onto the most
    /// violated row alone was already the QP's optimum (no solver call).
    pub projections: usize,
    /// Agent-steps where clarabel solved the QP.
    pub solves: usize,
    /// Agent-steps where the output differed from the nominal command by more than eps.
    pub interventions: usize,
    /// Solves that were infeasible or failed even without the margin (the agent braked instead).
    pub infeasible: usize,
    /// Solves infeasible with `margin` that succeeded when the barriers kept only touching
    /// distance (the margin is a preference; contact is the hard limit).
    #[serde(default)]
    pub relaxed: usize,
    /// Non-finite nominal commands rejected to braking.
    pub invalid_commands: usize,
}

/// One barrier row in "n . u >= rhs" form, with its gap for ordering.
#[derive(Clone, Copy, Debug)]
struct Barrier {
    n: Vec2,
    rhs: Real,
    gap: Real,
}

/// The filter with its QP and scratch rows.
#[derive(Debug)]
pub struct SafetyFilter {
    cfg: SafetyConfig,
    gamma: Real,
    qp: Qp,
    rows: Vec<Barrier>,
    halfplanes: Vec<(Vec2, Real)>,
    stats: SafetyStats,
}

impl SafetyFilter {
    /// A filter for a model with per-step velocity `damping` and step `dt` (s).
    pub fn new(cfg: SafetyConfig, damping: Real, dt: Real) -> Self {
        let gamma = if dt > 0.0 { damping / dt } else { 0.0 };
        let qp = Qp::new(cfg.max_rows.max(1));
        Self { cfg, gamma, qp, rows: Vec::new(), halfplanes: Vec::new(), stats: SafetyStats::default() }
    }

    /// The parameters.
    pub fn config(&self) -> &SafetyConfig {
        &self.cfg
    }

    /// Counters since the last reset.
    pub fn stats(&self) -> &SafetyStats {
        &self.stats
    }

    /// Zeroes the counters (start of an episode).
    pub fn reset_stats(&mut self) {
        self.stats = SafetyStats::default();
    }

    /// The safe command of agent `i` for nominal `u_nom`; `neighbours` are the agents it sees and
    /// `pursuer_visible` whether it sees the pursuer.
    pub fn filter(
        &mut self,
        world: &World,
        i: usize,
        u_nom: Vec2,
        neighbours: &[usize],
        pursuer_visible: bool,
    ) -> Vec2 {
        self.stats.calls += 1;
        let a_max = world.config().uav.max_accel;
        let v = world.velocities()[i];
        if !(u_nom.x.is_finite() && u_nom.y.is_finite()) {
            self.stats.invalid_commands += 1;
            self.stats.interventions += 1;
            return self.brake(v, a_max);
        }
        self.collect(world, i, neighbours, pursuer_visible, self.cfg.margin);
        let boxed = u_nom.x.abs() <= a_max && u_nom.y.abs() <= a_max;
        if boxed && self.rows.iter().all(|r| r.n.dot(&u_nom) >= r.rhs - 1e-12) {
            return u_nom;
        }
        // If the projection onto the most violated row is feasible for every row and the box, it is
        // the optimum: it minimises over a superset of the feasible set and lies inside it.
        if let Some(worst) =
            self.rows.iter().min_by(|a, b| (a.n.dot(&u_nom) - a.rhs).total_cmp(&(b.n.dot(&u_nom) - b.rhs)))
        {
            let u = u_nom + worst.n * (worst.rhs - worst.n.dot(&u_nom)).max(0.0);
            if u.x.abs() <= a_max
                && u.y.abs() <= a_max
                && self.rows.iter().all(|r| r.n.dot(&u) >= r.rhs - 1e-9)
            {
                self.stats.projections += 1;
                if (u - u_nom).norm() > self.cfg.intervention_eps {
                    self.stats.interventions += 1;
                }
                return u;
            }
        }
        self.stats.solves += 1;
        let mut solved = self.solve_rows(u_nom, a_max);
        if solved.is_none() && self.cfg.margin > 0.0 {
            // Squeezed inside the margin (a narrow gap, a neighbour pressing): keep only the
            // physical clearance rather than brake blindly.
            self.collect(world, i, neighbours, pursuer_visible, 0.0);
            solved = self.solve_rows(u_nom, a_max);
            if solved.is_some() {
                self.stats.relaxed += 1;
            }
        }
        let u = match solved {
            Some(u) => u,
            None => {
                self.stats.infeasible += 1;
                self.brake(v, a_max)
            }
        };
        if (u - u_nom).norm() > self.cfg.intervention_eps {
            self.stats.interventions += 1;
        }
        u
    }

    /// The QP over the collected rows (the closest `max_rows` when there are more).
    fn solve_rows(&mut self, u_nom: Vec2, a_max: Real) -> Option<Vec2> {
        let capacity = self.qp.capacity();
        if self.rows.len() > capacity {
            self.rows.sort_by(|a, b| a.gap.total_cmp(&b.gap));
        }
        // n . u >= rhs  <=>  (-n) . u <= -rhs
        match self.cfg.solver {
            QpSolver::Exact => {
                self.halfplanes.clear();
                self.halfplanes.extend(self.rows.iter().take(capacity).map(|r| (-r.n, -r.rhs)));
                project_2d(&self.halfplanes, u_nom, a_max)
            }
            QpSolver::Clarabel => {
                self.qp.clear();
                for r in self.rows.iter().take(capacity) {
                    self.qp.push(-r.n, -r.rhs);
                }
                self.qp.solve(u_nom, a_max).ok().map(|s| s.u)
            }
        }
    }

    fn brake(&self, v: Vec2, a_max: Real) -> Vec2 {
        let u = -v * self.cfg.brake_gain;
        let u = if u.x.is_finite() && u.y.is_finite() { u } else { Vec2::zeros() };
        vec2(u.x.clamp(-a_max, a_max), u.y.clamp(-a_max, a_max))
    }

    /// The barrier "n . u >= rhs" for a gap h with unit normal n (pointing away from the hazard),
    /// relative velocity v, curvature term `curv` = (|v|^2 - (n.v)^2) / d, and responsibility share.
    fn barrier(&self, n: Vec2, h: Real, v: Vec2, curv: Real, share: Real) -> Barrier {
        let nv = n.dot(&v);
        let rhs = share * (self.gamma * nv - curv - self.cfg.k1 * nv - self.cfg.k0 * h);
        Barrier { n, rhs, gap: h }
    }

    fn collect(&mut self, world: &World, i: usize, neighbours: &[usize], pursuer_visible: bool, m: Real) {
        self.rows.clear();
        let wc = world.config();
        let r = wc.uav.radius;
        let p = world.positions()[i];
        let v = world.velocities()[i];
        let range = self.cfg.range;
        let mut rows = std::mem::take(&mut self.rows);
        let disc = |rows: &mut Vec<Barrier>, c: Vec2, vc: Vec2, reach: Real, share: Real| {
            let d_vec = p - c;
            let d = d_vec.norm();
            let h = d - reach - m;
            if h < range && d > 1e-9 {
                let n = d_vec / d;
                let vr = v - vc;
                let curv = (vr.norm_squared() - n.dot(&vr).powi(2)).max(0.0) / d;
                rows.push(self.barrier(n, h, vr, curv, share));
            }
        };
        for o in world.obstacles() {
            disc(&mut rows, o.center, Vec2::zeros(), o.radius + r, 1.0);
        }
        for &j in neighbours {
            disc(&mut rows, world.positions()[j], world.velocities()[j], 2.0 * r, 0.5);
        }
        if pursuer_visible && self.cfg.avoid_pursuer {
            disc(&mut rows, world.pursuer_position(), world.pursuer_velocity(), wc.pursuer.radius + r, 1.0);
        }
        let hw = wc.arena.half_width;
        for (gap, n) in [
            (hw - p.x, vec2(-1.0, 0.0)),
            (hw + p.x, vec2(1.0, 0.0)),
            (hw - p.y, vec2(0.0, -1.0)),
            (hw + p.y, vec2(0.0, 1.0)),
        ] {
            let h = gap - r - m;
            if h < range {
                rows.push(self.barrier(n, h, v, 0.0, 1.0));
            }
        }
        self.rows = rows;
    }
}

impl SafetyConfig {
    /// The first value outside its range (keys inside `[safety]`).
    pub fn check(&self) -> Check {
        self.check_fields()
    }
}
