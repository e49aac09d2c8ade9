//! Grouping by goal and formation slots.
//!
//! Agents with the same goal that are connected through the neighbour graph form a group; a group
//! larger than `max_group` splits into concentric rings of near-equal size (nearest the goal on the
//! inner ring). Each group's members take the vertices of a regular polygon around the goal by an
//! optimal (Hungarian, minimum total squared distance) assignment, recomputed every step.

use crate::math::{Real, Vec2, polygon_vertex};
use crate::world::GoalId;

use super::assign::Assignment;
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

/// Builds [`FormationPlan`]s, keeping its scratch buffers between steps: after the first few
/// steps a plan costs no heap allocation.
#[derive(Clone, Debug)]
pub struct Planner {
    cfg: ControlConfig,
    plan: FormationPlan,
    parent: Vec<usize>,
    /// Agents sorted by (component root, index): each component is one run.
    order: Vec<(usize, usize)>,
    members: Vec<usize>,
    chunk: Vec<usize>,
    /// Member lists of earlier plans' groups, reused for the next plan's groups.
    spare: Vec<Vec<usize>>,
    assignment: Assignment,
}

impl Planner {
    /// A planner with the given controller parameters.
    pub fn new(cfg: ControlConfig) -> Self {
        Self {
            cfg,
            plan: FormationPlan::default(),
            parent: Vec::new(),
            order: Vec::new(),
            members: Vec::new(),
            chunk: Vec::new(),
            spare: Vec::new(),
            assignment: Assignment::new(),
        }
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
    /// agent `i`'s neighbours (symmetric). Cost: near-linear in the neighbour pairs for grouping,
    /// plus O(m^3) per formation of m <= `max_group` members for the slots.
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
        // A component's root is its smallest member (see `union`), so sorting by (root, index)
        // lists components in order of their smallest member, members in index order.
        self.order.clear();
        for i in 0..n {
            let root = find(&mut self.parent, i);
            self.order.push((root, i));
        }
        self.order.sort_unstable();
        let plan = &mut self.plan;
        for g in plan.groups.drain(..) {
            self.spare.push(g.members);
        }
        plan.slot.clear();
        plan.slot.resize(n, Vec2::zeros());
        plan.group_of.clear();
        plan.group_of.resize(n, usize::MAX);
        let mut start = 0;
        while start < n {
            let root = self.order[start].0;
            let end = start + self.order[start..].iter().take_while(|&&(r, _)| r == root).count();
            self.members.clear();
            self.members.extend(self.order[start..end].iter().map(|&(_, i)| i));
            start = end;
            let goal = goals[root];
            let center = goal_points.get(goal).copied().unwrap_or_else(Vec2::zeros);
            let mut scratch =
                Scratch { chunk: &mut self.chunk, spare: &mut self.spare, assignment: &mut self.assignment };
            split_and_assign(&self.cfg, positions, goal, center, &mut self.members, plan, &mut scratch);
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

/// The planner's buffers that one component's split borrows.
struct Scratch<'a> {
    chunk: &'a mut Vec<usize>,
    spare: &'a mut Vec<Vec<usize>>,
    assignment: &'a mut Assignment,
}

/// Splits one connected component into rings of at most `max_group` and assigns slots.
fn split_and_assign(
    cfg: &ControlConfig,
    positions: &[Vec2],
    goal: GoalId,
    center: Vec2,
    members: &mut [usize],
    plan: &mut FormationPlan,
    scratch: &mut Scratch<'_>,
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
        let chunk = &mut *scratch.chunk;
        chunk.clear();
        chunk.extend_from_slice(&members[start..start + size]);
        chunk.sort_unstable();
        start += size;
        let radius = ring_radius(cfg, size) + ring as Real * cfg.ring_spacing;
        let mut ordered = scratch.spare.pop().unwrap_or_default();
        assign_slots(positions, chunk, center, radius, scratch.assignment, &mut ordered);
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

/// Writes into `out` the members reordered so that `out[k]` takes polygon vertex `k`, minimising
/// the total squared distance (costs in um^2 as integers, so the optimum is exact).
fn assign_slots(
    positions: &[Vec2],
    members: &[usize],
    center: Vec2,
    radius: Real,
    assignment: &mut Assignment,
    out: &mut Vec<usize>,
) {
    out.clear();
    let m = members.len();
    if m <= 1 {
        out.extend_from_slice(members);
        return;
    }
    assignment.solve(m, |r, c| {
        let slot = center + polygon_vertex(m, c, radius);
        ((positions[members[r]] - slot).norm_squared() * 1e6).round() as i64
    });
    out.extend((0..m).map(|c| members[assignment.row_of_col(c)]));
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
        // Five slots 1.0 m apart need a ring of 1 / (2 sin 36 deg) = 0.851 m; the second ring adds 0.8 m.
        let r5 = 1.0 / (2.0 * (std::f64::consts::PI / 5.0).sin());
        assert!((plan.groups[1].radius - (r5 + 0.8)).abs() < 1e-12);
        // Eight slots at 0.8 m would sit 0.61 m apart; the ring widens to keep 1.0 m (1.307 m).
        let cfg = ControlConfig::default();
        assert_eq!(ring_radius(&cfg, 4), 0.8);
        assert!((ring_radius(&cfg, 6) - 1.0).abs() < 1e-12);
        let r8 = ring_radius(&cfg, 8);
        assert!((2.0 * r8 * (std::f64::consts::PI / 8.0).sin() - 1.0).abs() < 1e-12);
        assert!((r8 - 1.3066).abs() < 1e-4);
        for g in &plan.groups {
            assert!(g.members.len() >= 3 && g.members.len() <= 8);
        }
    }

    #[test]
    fn slot_assignment_is_optimal_against_brute_force() {
        let pos = vec![vec2(0.3, 0.9), vec2(-1.0, 0.1), vec2(0.7, -0.8), vec2(-0.2, -1.2)];
        let center = Vec2::zeros();
        let mut got = Vec::new();
        assign_slots(&pos, &[0, 1, 2, 3], center, 0.8, &mut Assignment::new(), &mut got);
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
