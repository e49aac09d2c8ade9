//! Grouping by goal and formation slots.
//!
//! Agents with the same goal that are connected through the neighbour graph form a group; a group
//! larger than `max_group` splits into concentric rings of near-equal size (nearest the goal on the
//! inner ring). Each group's members take the vertices of a regular polygon around the goal by an
//! optimal (Hungarian, minimum total squared distance) assignment, recomputed every step.

use pathfinding::kuhn_munkres::kuhn_munkres_min;
use pathfinding::matrix::Matrix;

use crate::math::{Real, Vec2, polygon_vertex};
use crate::world::GoalId;

use super::config::ControlConfig;

/// The ideal shape of an `m`-member group of ring radius `radius`, relative to its centre.
pub fn ideal_shape(m: usize, radius: Real) -> impl Iterator<Item = Vec2> {
    (0..m).map(move |k| polygon_vertex(m, k, radius))
}

/// One group: agents sharing a goal and connected through neighbours.
#[derive(Clone, Debug, PartialEq)]
pub struct Group {
    /// Their common goal.
    pub goal: GoalId,
    /// Centre of the formation (the goal point), in m.
    pub center: Vec2,
    /// Ring radius of this group's polygon, in m.
    pub radius: Real,
    /// Member agent indices; `members[k]` takes slot `k`.
    pub members: Vec<usize>,
}

impl Group {
    /// Slot `k` of this group, in world coordinates.
    pub fn slot(&self, k: usize) -> Vec2 {
        self.center + polygon_vertex(self.members.len(), k, self.radius)
    }
}

/// The grouping and slot of every agent for one step.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FormationPlan {
    /// The groups, ordered by their smallest member index (ring order within a split).
    pub groups: Vec<Group>,
    /// Slot position of each agent, in m.
    pub slot: Vec<Vec2>,
    /// Index into `groups` of each agent's group.
    pub group_of: Vec<usize>,
}

/// Builds [`FormationPlan`]s, keeping its scratch buffers between steps.
#[derive(Clone, Debug)]
pub struct Planner {
    cfg: ControlConfig,
    plan: FormationPlan,
    parent: Vec<usize>,
}

impl Planner {
    /// A planner with the given controller parameters.
    pub fn new(cfg: ControlConfig) -> Self {
        Self { cfg, plan: FormationPlan::default(), parent: Vec::new() }
    }

    /// The controller parameters.
    pub fn config(&self) -> &ControlConfig {
        &self.cfg
    }

    /// The last plan.
    pub fn current(&self) -> &FormationPlan {
        &self.plan
    }

    /// Groups agents and assigns slots. `goals[i]` indexes `goal_points`; `neighbours[i]` lists
    /// agent `i`'s neighbours (symmetric).
    pub fn plan(
        &mut self,
        positions: &[Vec2],
        goals: &[GoalId],
        goal_points: &[Vec2],
        neighbours: &[Vec<usize>],
    ) -> &FormationPlan {
        let n = positions.len();
        debug_assert_eq!(goals.len(), n);
        self.parent.clear();
        self.parent.extend(0..n);
        for i in 0..n {
            for &j in neighbours.get(i).map_or(&[][..], Vec::as_slice) {
                if j < n && goals[i] == goals[j] {
                    union(&mut self.parent, i, j);
                }
            }
        }
        let plan = &mut self.plan;
        plan.groups.clear();
        plan.slot.clear();
        plan.slot.resize(n, Vec2::zeros());
        plan.group_of.clear();
        plan.group_of.resize(n, usize::MAX);
        // Components in order of their smallest member (the root search is deterministic).
        let mut members = Vec::new();
        for (i, &goal) in goals.iter().enumerate() {
            if plan.group_of[i] != usize::MAX {
                continue;
            }
            let root = find(&mut self.parent, i);
            members.clear();
            members.extend((i..n).filter(|&j| find(&mut self.parent, j) == root));
            let center = goal_points.get(goal).copied().unwrap_or_else(Vec2::zeros);
            split_and_assign(&self.cfg, positions, goal, center, &mut members, plan);
        }
        &self.plan
    }
}

fn find(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}

fn union(parent: &mut [usize], a: usize, b: usize) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra != rb {
        // The smaller index becomes the root, so roots do not depend on edge order.
        let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
        parent[hi] = lo;
    }
}

/// Splits one connected component into rings of at most `max_group` and assigns slots.
fn split_and_assign(
    cfg: &ControlConfig,
    positions: &[Vec2],
    goal: GoalId,
    center: Vec2,
    members: &mut [usize],
    plan: &mut FormationPlan,
) {
    let m = members.len();
    let cap = cfg.max_group.max(1);
    let rings = m.div_ceil(cap);
    if rings > 1 {
        // Nearest the goal first (ties by index), so the inner ring fills from the front.
        members.sort_by(|&a, &b| {
            let da = (positions[a] - center).norm_squared();
            let db = (positions[b] - center).norm_squared();
            da.total_cmp(&db).then(a.cmp(&b))
        });
    }
    let (base, extra) = (m / rings, m % rings);
    let mut start = 0;
    for ring in 0..rings {
        let size = base + usize::from(ring < extra);
        let mut chunk: Vec<usize> = members[start..start + size].to_vec();
        chunk.sort_unstable();
        start += size;
        let radius = ring_radius(cfg, size) + ring as Real * cfg.ring_spacing;
        let ordered = assign_slots(positions, &chunk, center, radius);
        let g = plan.groups.len();
        let group = Group { goal, center, radius, members: ordered };
        for (k, &a) in group.members.iter().enumerate() {
            plan.slot[a] = group.slot(k);
            plan.group_of[a] = g;
        }
        plan.groups.push(group);
    }
}

/// Radius of an `m`-slot ring: `formation_radius`, widened so neighbouring slots stay
/// `min_slot_spacing` apart (the side of a regular m-gon of radius r is 2 r sin(pi / m)).
pub fn ring_radius(cfg: &ControlConfig, m: usize) -> Real {
    if m < 2 {
        return cfg.formation_radius;
    }
    let side = 2.0 * (std::f64::consts::PI / m as Real).sin();
    cfg.formation_radius.max(cfg.min_slot_spacing / side)
}

/// Members reordered so that `result[k]` takes polygon vertex `k`, minimising the total squared
/// distance (costs in um^2 as integers: kuhn_munkres needs an `Ord` weight).
fn assign_slots(positions: &[Vec2], members: &[usize], center: Vec2, radius: Real) -> Vec<usize> {
    let m = members.len();
    if m <= 1 {
        return members.to_vec();
    }
    let weights = Matrix::from_fn(m, m, |(r, c)| {
        let slot = center + polygon_vertex(m, c, radius);
        ((positions[members[r]] - slot).norm_squared() * 1e6).round() as i64
    });
    let (_, col_of_row) = kuhn_munkres_min(&weights);
    let mut out = vec![0; m];
    for (r, &c) in col_of_row.iter().enumerate() {
        out[c] = members[r];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::vec2;

    fn all_neighbours(n: usize) -> Vec<Vec<usize>> {
        (0..n).map(|i| (0..n).filter(|&j| j != i).collect()).collect()
    }

    #[test]
    fn same_goal_connected_agents_group_and_others_do_not() {
        let pos = vec![vec2(0.0, 0.0), vec2(1.0, 0.0), vec2(2.0, 0.0), vec2(9.0, 9.0)];
        // 0-1-2 chained neighbours; 3 alone. Agent 2 has another goal.
        let nb = vec![vec![1], vec![0, 2], vec![1], vec![]];
        let goals = vec![0, 0, 1, 0];
        let pts = vec![vec2(-8.0, 0.0), vec2(8.0, 0.0)];
        let mut p = Planner::new(ControlConfig::default());
        let plan = p.plan(&pos, &goals, &pts, &nb);
        let sets: Vec<Vec<usize>> = plan
            .groups
            .iter()
            .map(|g| {
                let mut m = g.members.clone();
                m.sort();
                m
            })
            .collect();
        assert_eq!(sets, vec![vec![0, 1], vec![2], vec![3]]);
        assert_eq!(plan.slot[2], vec2(8.0, 0.0), "a lone agent's slot is the goal itself");
    }

    #[test]
    fn eleven_agents_split_into_rings_of_six_and_five() {
        let pos: Vec<Vec2> = (0..11).map(|i| vec2(i as Real * 0.3, 0.0)).collect();
        let goals = vec![0; 11];
        let pts = vec![vec2(10.0, 0.0)];
        let mut p = Planner::new(ControlConfig::default());
        let plan = p.plan(&pos, &goals, &pts, &all_neighbours(11));
        let sizes: Vec<usize> = plan.groups.iter().map(|g| g.members.len()).collect();
        assert_eq!(sizes, vec![6, 5]);
        // The six nearest the goal (x = 1.5 .. 3.0) form the inner ring.
        let mut inner = plan.groups[0].members.clone();
        inner.sort();
        assert_eq!(inner, vec![5, 6, 7, 8, 9, 10]);
        assert!((plan.groups[1].radius - 1.6).abs() < 1e-12);
        // Eight slots at 0.8 m would sit 0.61 m apart; the ring widens to keep 0.7 m.
        let cfg = ControlConfig::default();
        assert_eq!(ring_radius(&cfg, 6), 0.8);
        let r8 = ring_radius(&cfg, 8);
        assert!((2.0 * r8 * (std::f64::consts::PI / 8.0).sin() - 0.7).abs() < 1e-12);
        for g in &plan.groups {
            assert!(g.members.len() >= 3 && g.members.len() <= 8);
        }
    }

    #[test]
    fn slot_assignment_is_optimal_against_brute_force() {
        let pos = vec![vec2(0.3, 0.9), vec2(-1.0, 0.1), vec2(0.7, -0.8), vec2(-0.2, -1.2)];
        let center = Vec2::zeros();
        let got = assign_slots(&pos, &[0, 1, 2, 3], center, 0.8);
        let cost = |order: &[usize]| -> Real {
            order.iter().enumerate().map(|(k, &a)| (pos[a] - polygon_vertex(4, k, 0.8)).norm_squared()).sum()
        };
        let mut best = Real::INFINITY;
        let mut perm = [0usize, 1, 2, 3];
        permute(&mut perm, 0, &mut |p| best = best.min(cost(p)));
        assert!((cost(&got) - best).abs() < 1e-5, "{} vs {}", cost(&got), best);
    }

    fn permute(a: &mut [usize; 4], k: usize, f: &mut impl FnMut(&[usize])) {
        if k == a.len() {
            f(a);
            return;
        }
        for i in k..a.len() {
            a.swap(k, i);
            permute(a, k + 1, f);
            a.swap(k, i);
        }
    }
}
