//! [`SwarmEnv`]: the DS-CEFC environment. `reset(seed)`, `set_goals(..)` at each high-level
//! decision, `step(pursuer)` every simulation step; observations o_i, global state s, reward
//! components and episode statistics.
//!
//! One step: nominal mid-layer commands from the current formation plan, the low level's update
//! of every body (`dynamics.kind`: the point mass or the PX4-style quadrotor), a rapier step
//! (contacts), then neighbours, the new formation plan, coverage and reward on the post-step
//! state.

use crate::control::{FormationPlan, Planner, SafetyFilter, ideal_shape, nominal_command};
use crate::dynamics::{LowLevel, LowLevelMetrics, PointMass, make_low_level};
use crate::math::{Real, Vec2, centroid, hausdorff};
use crate::world::{BodyKind, CoverRule, DecayPer, GoalId, PursuerKind, World};

use super::config::EnvConfig;
use super::config::{DangerTime, Navigation};
use super::observation::{EpisodeInfo, Observation, PursuerSighting};
use super::pursuer::{PursuerPolicy, PursuerView};
use super::reward::{
    RewardTerms, collision_term, completion_term, enemy_term_of, lagged_formation, navigation_all_targets,
    navigation_all_targets_mean, navigation_own_goal,
};

/// What one step returns.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepOutcome {
    /// This step's reward components.
    pub terms: RewardTerms,
    /// This step's weighted reward R.
    pub reward: Real,
    /// Targets completed during this step.
    pub completed: usize,
    /// True once the episode has reached its step limit.
    pub done: bool,
}

/// The swarm environment of one episode at a time.
pub struct SwarmEnv {
    cfg: EnvConfig,
    world: World,
    planner: Planner,
    safety: SafetyFilter,
    uav_model: Box<dyn LowLevel>,
    pursuer_model: PointMass,
    seed: u64,
    goals: Vec<GoalId>,
    neighbours: Vec<Vec<usize>>,
    /// Agents taken out of the swarm (a lost SITL vehicle): nobody's neighbour in the high and
    /// mid layers, still a body the others sense and avoid.
    out: Vec<bool>,
    /// `neighbours` without the agents taken out; kept only once one is.
    linked: Vec<Vec<usize>>,
    info: EpisodeInfo,
    // Scratch, kept between steps.
    commands: Vec<Vec2>,
    nominal: Vec<Vec2>,
    clearances: Vec<Real>,
    goal_points: Vec<Vec2>,
    urgency: Vec<Real>,
    covering: Vec<usize>,
    covers: Vec<(Real, usize)>,
    rel: Vec<Vec2>,
    ideal: Vec<Vec2>,
    /// F of the previous step (the formation lag's memory; 0 before the first step).
    last_formation: Real,
    /// Which agents have touched an obstacle, wall or UAV this episode.
    collided: Vec<bool>,
}

impl SwarmEnv {
    /// A new environment, reset to episode `seed`.
    pub fn new(cfg: EnvConfig, seed: u64) -> Self {
        let world = World::new(&cfg.world, cfg.episode.dt, seed);
        let u = &cfg.world.uav;
        let p = &cfg.world.pursuer;
        let damping = cfg.dynamics.point_mass.damping;
        let mut env = Self {
            planner: Planner::new(cfg.control.clone()),
            safety: SafetyFilter::new(cfg.safety.clone(), damping, cfg.episode.dt),
            uav_model: make_low_level(&cfg.dynamics, u.max_speed, u.max_accel),
            pursuer_model: PointMass::new(damping, p.max_speed, p.max_accel),
            world,
            cfg,
            seed,
            goals: Vec::new(),
            neighbours: Vec::new(),
            out: Vec::new(),
            linked: Vec::new(),
            info: EpisodeInfo::default(),
            commands: Vec::new(),
            nominal: Vec::new(),
            clearances: Vec::new(),
            goal_points: Vec::new(),
            urgency: Vec::new(),
            covering: Vec::new(),
            covers: Vec::new(),
            rel: Vec::new(),
            ideal: Vec::new(),
            last_formation: 0.0,
            collided: Vec::new(),
        };
        env.reset(seed);
        env
    }

    /// Starts episode `seed`: a new scene, every agent's goal the grid point nearest to it, zeroed
    /// statistics. The same seed always gives the same scene.
    pub fn reset(&mut self, seed: u64) {
        self.seed = seed;
        self.world = World::new(&self.cfg.world, self.cfg.episode.dt, seed);
        if self.cfg.world.pursuer.kind == PursuerKind::None {
            self.world.park_pursuer();
        }
        self.uav_model.reset(self.world.positions());
        let n = self.world.num_uavs();
        let grid = self.world.targets().grid();
        self.goals = self
            .world
            .positions()
            .iter()
            .map(|p| {
                (0..grid.len())
                    .min_by(|&a, &b| (grid[a] - p).norm_squared().total_cmp(&(grid[b] - p).norm_squared()))
                    .unwrap_or(0)
            })
            .collect();
        self.neighbours = vec![Vec::new(); n];
        self.out = vec![false; n];
        self.linked.clear();
        self.last_formation = 0.0;
        self.collided = vec![false; n];
        self.safety.reset_stats();
        self.info = EpisodeInfo {
            min_separation: self.cfg.world.comm.radius,
            min_obstacle_gap: 2.0 * self.cfg.world.arena.half_width,
            min_wall_gap: 2.0 * self.cfg.world.arena.half_width,
            ..EpisodeInfo::default()
        };
        self.refresh_neighbours();
        self.replan();
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// The seed of the current episode.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The physical world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// Number of UAVs.
    pub fn num_agents(&self) -> usize {
        self.world.num_uavs()
    }

    /// The candidate goals G.
    pub fn goal_points(&self) -> &[Vec2] {
        self.world.targets().grid()
    }

    /// Steps taken in this episode.
    pub fn step_index(&self) -> usize {
        self.world.time_step()
    }

    /// True once the step limit is reached.
    pub fn done(&self) -> bool {
        self.step_index() >= self.cfg.episode.steps
    }

    /// True when a high-level decision is due before the next step.
    pub fn decision_due(&self) -> bool {
        let k = self.cfg.episode.decision_interval.max(1);
        !self.done() && self.step_index().is_multiple_of(k)
    }

    /// Current goals, one per agent.
    pub fn goals(&self) -> &[GoalId] {
        &self.goals
    }

    /// Sets the agents' goals (the high-level action). Entries beyond the agent count are ignored;
    /// a goal outside G keeps the agent's previous goal.
    pub fn set_goals(&mut self, goals: &[GoalId]) {
        let g = self.goal_points().len();
        for (cur, &new) in self.goals.iter_mut().zip(goals) {
            if new < g {
                *cur = new;
            }
        }
        self.replan();
    }

    /// Places agent `i` at `position` with `velocity` (hand-built scenes); neighbours and the
    /// formation plan follow at once.
    pub fn place_agent(&mut self, i: usize, position: Vec2, velocity: Vec2) {
        self.world.set_uav_state(i, position, velocity);
        self.uav_model.place(i, position, velocity);
        self.refresh_neighbours();
        self.replan();
    }

    /// Places the pursuer (hand-built scenes).
    pub fn place_pursuer(&mut self, position: Vec2, velocity: Vec2) {
        self.world.set_pursuer_state(position, velocity);
    }

    /// Direct neighbour lists (centres closer than the communication radius), by agent.
    pub fn neighbours(&self) -> &[Vec<usize>] {
        &self.neighbours
    }

    /// The neighbour lists the high and mid layers use: [`SwarmEnv::neighbours`] without the
    /// agents taken out of the swarm.
    pub fn linked(&self) -> &[Vec<usize>] {
        if self.linked.is_empty() { &self.neighbours } else { &self.linked }
    }

    /// Takes agent `i` out of the swarm (a SITL vehicle that was lost and holds where it is): from
    /// now on it hears nobody and nobody hears it, so it joins no formation; the safety filter
    /// and the collision figures still see its body. Until the next reset.
    pub fn take_out(&mut self, i: usize) {
        if let Some(o) = self.out.get_mut(i) {
            *o = true;
            self.refresh_neighbours();
            self.replan();
        }
    }

    /// Whether agent `i` was taken out of the swarm.
    pub fn is_out(&self, i: usize) -> bool {
        self.out.get(i).copied().unwrap_or(false)
    }

    /// The agents whose messages reach agent `i` within `hops` neighbour hops (excluding `i`),
    /// in increasing index order.
    pub fn reachable(&self, i: usize, hops: usize) -> Vec<usize> {
        let n = self.num_agents();
        let mut depth = vec![usize::MAX; n];
        if i >= n {
            return Vec::new();
        }
        depth[i] = 0;
        let mut frontier = vec![i];
        for d in 1..=hops {
            let mut next = Vec::new();
            for &a in &frontier {
                for &b in &self.linked()[a] {
                    if depth[b] == usize::MAX {
                        depth[b] = d;
                        next.push(b);
                    }
                }
            }
            frontier = next;
        }
        (0..n).filter(|&j| j != i && depth[j] != usize::MAX).collect()
    }

    /// The current formation plan (groups and slots).
    pub fn plan(&self) -> &FormationPlan {
        self.planner.current()
    }

    /// Statistics of the episode so far.
    pub fn info(&self) -> &EpisodeInfo {
        &self.info
    }

    /// Whether agent `i` currently has the pursuer in its observation: always when
    /// `sensors.enemy_range` is 0 (the paper's o_i), else strictly within that range; never when
    /// there is no pursuer.
    pub fn sees_pursuer(&self, i: usize) -> bool {
        if self.cfg.world.pursuer.kind == PursuerKind::None {
            return false;
        }
        let r = self.cfg.world.sensors.enemy_range;
        self.world
            .positions()
            .get(i)
            .is_some_and(|p| r == 0.0 || (p - self.world.pursuer_position()).norm() < r)
    }

    /// Fills `out` with agent `i`'s observation o_i.
    pub fn observe_into(&self, i: usize, out: &mut Observation) {
        let s = &self.cfg.world.sensors;
        out.agent = i;
        out.position = self.world.positions()[i];
        out.velocity = self.world.velocities()[i];
        out.pursuer = self.sees_pursuer(i).then(|| PursuerSighting {
            position: self.world.pursuer_position(),
            velocity: self.world.pursuer_velocity(),
        });
        out.targets.clear();
        out.targets.extend_from_slice(self.world.targets().active());
        out.rays.resize(s.rays, 0.0);
        self.world.ray_scan(out.position, s.ray_range, &mut out.rays);
        out.goal = self.goals[i];
        out.neighbours.clear();
        out.neighbours.extend_from_slice(&self.linked()[i]);
    }

    /// Every agent's observation.
    pub fn observations(&self) -> Vec<Observation> {
        (0..self.num_agents())
            .map(|i| {
                let mut o = Observation::default();
                self.observe_into(i, &mut o);
                o
            })
            .collect()
    }

    /// Length of [`Self::state_vector`]: 4 n + 4 + 3 K.
    pub fn state_dim(&self) -> usize {
        4 * self.num_agents() + 4 + 3 * self.cfg.world.targets.active
    }

    /// The global state s as a fixed-size vector: each UAV's (x, y, vx, vy), the pursuer's
    /// (x, y, vx, vy), each active target's (x, y, urgency); positions divided by the arena half width.
    pub fn state_vector(&self, out: &mut Vec<f32>) {
        let h = self.cfg.world.arena.half_width;
        out.clear();
        let mut push =
            |p: Vec2, v: Vec2| out.extend([(p.x / h) as f32, (p.y / h) as f32, v.x as f32, v.y as f32]);
        for (p, v) in self.world.positions().iter().zip(self.world.velocities()) {
            push(*p, *v);
        }
        push(self.world.pursuer_position(), self.world.pursuer_velocity());
        let k = self.cfg.world.targets.active;
        let active = self.world.targets().active();
        for slot in 0..k {
            match active.get(slot) {
                Some(t) => {
                    out.extend([(t.position.x / h) as f32, (t.position.y / h) as f32, t.urgency as f32])
                }
                None => out.extend([0.0, 0.0, 0.0]),
            }
        }
    }

    /// What the pursuer sees.
    pub fn pursuer_view(&self) -> PursuerView<'_> {
        PursuerView {
            position: self.world.pursuer_position(),
            velocity: self.world.pursuer_velocity(),
            uav_positions: self.world.positions(),
            uav_velocities: self.world.velocities(),
            obstacles: self.world.obstacles(),
            half_width: self.cfg.world.arena.half_width,
            config: &self.cfg.world.pursuer,
        }
    }

    /// The commands sent to the dynamics in the last step (after the safety filter), in m/s^2.
    pub fn commands(&self) -> &[Vec2] {
        &self.commands
    }

    /// The nominal formation commands of the last step (before the safety filter), in m/s^2.
    pub fn nominal_commands(&self) -> &[Vec2] {
        &self.nominal
    }

    /// The low layer's metrics so far.
    pub fn low_level_metrics(&self) -> LowLevelMetrics {
        self.uav_model.metrics()
    }

    /// Advances one step with `pursuer` driving the adversary.
    pub fn step(&mut self, pursuer: &mut dyn PursuerPolicy) -> StepOutcome {
        self.step_with(pursuer, None)
    }

    /// Advances one step with `accelerations` (one per UAV, in m/s^2, world frame) in place of
    /// the formation controller's commands: a low-level learner's actions. The safety filter
    /// still applies when `safety.enabled`, and the low layer limits them to `uav.max_accel`.
    /// Panics if there is not one per UAV (callers check).
    pub fn step_commanded(&mut self, pursuer: &mut dyn PursuerPolicy, accelerations: &[Vec2]) -> StepOutcome {
        assert_eq!(accelerations.len(), self.num_agents(), "one acceleration per UAV");
        self.step_with(pursuer, Some(accelerations))
    }

    fn step_with(&mut self, pursuer: &mut dyn PursuerPolicy, accelerations: Option<&[Vec2]>) -> StepOutcome {
        self.mid_layer(accelerations);
        let dt = self.cfg.episode.dt;
        for i in 0..self.num_agents() {
            let v = self.uav_model.advance(i, self.world.velocities()[i], self.commands[i], dt);
            self.world.set_uav_velocity(i, v);
        }
        self.finish_step(pursuer, None)
    }

    /// The mid layer's commands for the present state, in m/s^2, world frame: the formation
    /// controller's (after the safety filter when `safety.enabled`), what [`SwarmEnv::step`] would
    /// fly. For bodies flown elsewhere (`rally sitl`), followed by [`SwarmEnv::step_reported`].
    pub fn plan_commands(&mut self) -> &[Vec2] {
        self.mid_layer(None);
        &self.commands
    }

    /// Advances one step with the UAV bodies where they were reported, `(position, velocity)` per
    /// UAV in the world frame (the state a real autopilot sent after flying
    /// [`SwarmEnv::plan_commands`]): the pursuer moves, then every UAV body is placed at its report,
    /// and the step is scored as a simulated one. Panics if there is not one per UAV (callers check).
    pub fn step_reported(&mut self, pursuer: &mut dyn PursuerPolicy, bodies: &[(Vec2, Vec2)]) -> StepOutcome {
        assert_eq!(bodies.len(), self.num_agents(), "one reported body per UAV");
        self.finish_step(pursuer, Some(bodies))
    }

    /// The setpoints an autopilot flying accelerations (a double integrator, as PX4's offboard
    /// acceleration setpoints are) needs in order to answer the last [`SwarmEnv::plan_commands`]
    /// as the point mass would, in m/s^2, world frame: with `dynamics.px4.mpe_reference` the
    /// acceleration the point mass realises from each command at the UAV's present velocity (its
    /// damping and speed limit included), as the in-process `px4` low layer flies it; without, the
    /// command clamped to `uav.max_accel`. Either is then clamped to what PX4's tilt limit lets
    /// it fly, g tan(`dynamics.px4.mpc_tiltmax_air_deg`).
    pub fn autopilot_setpoints(&self) -> Vec<Vec2> {
        let u = &self.cfg.world.uav;
        let dt = self.cfg.episode.dt;
        let pm = PointMass::new(self.cfg.dynamics.point_mass.damping, u.max_speed, u.max_accel);
        let v = self.world.velocities();
        // PX4 flies a horizontal acceleration only up to the tilt limit: g tan(MPC_TILTMAX_AIR).
        let tilt_limit = 9.80665 * self.cfg.dynamics.px4.mpc_tiltmax_air_deg.to_radians().tan();
        self.commands
            .iter()
            .zip(v)
            .map(|(&a, &v0)| {
                let sp = if self.cfg.dynamics.px4.mpe_reference {
                    (pm.next_velocity(v0, a, dt) - v0) / dt
                } else {
                    crate::math::clamp_norm(a, u.max_accel)
                };
                crate::math::clamp_norm(sp, tilt_limit)
            })
            .collect()
    }

    fn mid_layer(&mut self, accelerations: Option<&[Vec2]>) {
        let n = self.num_agents();
        self.commands.clear();
        self.nominal.clear();
        for i in 0..n {
            let seen = self.sees_pursuer(i);
            let u = match accelerations {
                Some(a) => a[i],
                None => {
                    let slot = self.planner.current().slot[i];
                    nominal_command(&self.cfg.control, &self.world, i, slot, &self.linked()[i], seen)
                }
            };
            self.nominal.push(u);
            let u = if self.cfg.safety.enabled {
                self.safety.filter(&self.world, i, u, &self.neighbours[i], seen)
            } else {
                u
            };
            self.commands.push(u);
        }
    }

    /// The rest of a step once the UAVs' velocities are set: the pursuer, the physics, the UAVs
    /// synced to their model (or placed at `reported`), the plan, the score.
    fn finish_step(
        &mut self,
        pursuer: &mut dyn PursuerPolicy,
        reported: Option<&[(Vec2, Vec2)]>,
    ) -> StepOutcome {
        let dt = self.cfg.episode.dt;
        let n = self.num_agents();
        if self.cfg.world.pursuer.kind != PursuerKind::None {
            let a = pursuer.act(&self.pursuer_view());
            let v = self.pursuer_model.next_velocity(self.world.pursuer_velocity(), a, dt);
            self.world.set_pursuer_velocity(v);
        }
        self.world.step();
        match reported {
            None => {
                for i in 0..n {
                    let v = self.uav_model.sync(i, self.world.positions()[i], self.world.velocities()[i]);
                    self.world.sync_uav_velocity(i, v);
                }
            }
            Some(bodies) => {
                for (i, &(p, v)) in bodies.iter().enumerate() {
                    self.world.set_uav_state(i, p, v);
                    self.uav_model.place(i, p, v);
                }
            }
        }
        self.refresh_neighbours();
        self.replan();
        let (terms, completed) = self.score();
        self.info.steps += 1;
        self.info.safety = *self.safety.stats();
        self.info.low_level = self.uav_model.metrics();
        StepOutcome { terms, reward: terms.total(&self.cfg.reward.weights), completed, done: self.done() }
    }

    fn refresh_neighbours(&mut self) {
        let r = self.cfg.world.comm.radius;
        for i in 0..self.num_agents() {
            self.world.neighbours(i, r, &mut self.neighbours[i]);
        }
        if self.out.iter().any(|&o| o) {
            self.linked.clone_from(&self.neighbours);
            for (i, l) in self.linked.iter_mut().enumerate() {
                if self.out[i] {
                    l.clear();
                } else {
                    l.retain(|&j| !self.out[j]);
                }
            }
        }
    }

    fn replan(&mut self) {
        let linked = if self.linked.is_empty() { &self.neighbours } else { &self.linked };
        self.planner.plan(self.world.positions(), &self.goals, self.world.targets().grid(), linked);
    }

    /// Reward terms, coverage and statistics of the post-step state.
    fn score(&mut self) -> (RewardTerms, usize) {
        let wc = &self.cfg.world;
        let tc = &wc.targets;
        let positions = self.world.positions();
        let r = wc.uav.radius;
        let mut terms = RewardTerms::default();

        // Formations: groups of at least min_members; F (Eq. 15) and coverage (Eq. 17-19).
        let active = self.world.targets().active();
        self.covering.clear();
        self.covering.resize(active.len(), 0);
        self.covers.clear();
        let mut hausdorff_sum = 0.0;
        let mut in_formation = 0;
        for g in &self.planner.current().groups {
            if g.members.len() < tc.min_members {
                continue;
            }
            let c = centroid(g.members.iter().map(|&a| positions[a])).unwrap_or(g.center);
            self.rel.clear();
            self.rel.extend(g.members.iter().map(|&a| positions[a] - c));
            self.ideal.clear();
            self.ideal.extend(ideal_shape(g.members.len(), g.radius));
            let err = hausdorff(&self.rel, &self.ideal);
            hausdorff_sum += err;
            if err >= tc.max_formation_error {
                continue;
            }
            let n = g.members.len();
            in_formation += n;
            let count = match tc.decay_per {
                DecayPer::Member => n,
                DecayPer::Formation => 1,
            };
            for (k, t) in active.iter().enumerate() {
                let covers = match tc.cover_rule {
                    CoverRule::Centroid => (c - t.position).norm() <= tc.cover_radius,
                    CoverRule::AllMembers => {
                        g.members.iter().all(|&a| (positions[a] - t.position).norm() <= tc.cover_radius)
                    }
                };
                if covers {
                    self.covering[k] += count;
                    self.covers.push((t.urgency, n));
                }
            }
        }
        terms.formation = lagged_formation(hausdorff_sum, self.last_formation, self.cfg.reward.formation_lag);
        self.last_formation = terms.formation;
        terms.completion = completion_term(&self.covers);
        self.info.formation_time += in_formation as Real * self.cfg.episode.dt;

        // Navigation (Eq. 16): every agent to every active target, or each to its own goal.
        terms.navigation = match self.cfg.reward.navigation {
            Navigation::AllTargets => navigation_all_targets(positions, active),
            Navigation::AllTargetsMean => navigation_all_targets_mean(positions, active),
            Navigation::OwnGoal => {
                let grid = self.world.targets().grid();
                self.goal_points.clear();
                self.goal_points.extend(self.goals.iter().map(|&g| grid[g]));
                self.urgency.clear();
                let inactive = self.cfg.reward.inactive_goal_urgency;
                let targets = self.world.targets();
                self.urgency.extend(self.goals.iter().map(|&g| targets.urgency_of(g).unwrap_or(inactive)));
                navigation_own_goal(positions, &self.goal_points, &self.urgency)
            }
        };

        // Enemy interference and threat time.
        let pe = self.world.pursuer_position();
        let rc = &self.cfg.reward;
        let er = rc.enemy_radius;
        terms.enemy = enemy_term_of(positions, pe, er, rc.enemy_form, rc.enemy_agents);
        let threatened = positions.iter().filter(|p| (*p - pe).norm() < er).count();
        self.info.threat_time += threatened as Real * self.cfg.episode.dt;
        let per = match rc.danger_time {
            DangerTime::PerUav => positions.len().max(1) as Real,
            DangerTime::SwarmTotal => 1.0,
        };
        *self.info.danger_time.get_or_insert(0.0) += threatened as Real * self.cfg.episode.dt / per;

        // Collision penalty on the closest obstacle, wall or agent, surface to surface.
        self.clearances.clear();
        for i in 0..positions.len() {
            let (og, wg) = (self.world.obstacle_gap(i), self.world.wall_gap(i));
            self.info.min_obstacle_gap = self.info.min_obstacle_gap.min(og);
            self.info.min_wall_gap = self.info.min_wall_gap.min(wg);
            let mut d = og.min(wg);
            for &j in &self.neighbours[i] {
                let centre = (positions[i] - positions[j]).norm();
                self.info.min_separation = self.info.min_separation.min(centre);
                d = d.min((centre - 2.0 * r).max(0.0));
            }
            self.clearances.push(d);
        }
        terms.collision = collision_term(&self.clearances);

        for c in self.world.contacts() {
            match (c.a, c.b) {
                (BodyKind::Uav(_), BodyKind::Pursuer) | (BodyKind::Pursuer, BodyKind::Uav(_)) => {
                    self.info.pursuer_contacts += 1
                }
                (BodyKind::Uav(a), other) | (other, BodyKind::Uav(a)) => {
                    self.info.collisions += 1;
                    for i in [Some(a), if let BodyKind::Uav(b) = other { Some(b) } else { None }]
                        .into_iter()
                        .flatten()
                    {
                        if let Some(c) = self.collided.get_mut(i) {
                            *c = true;
                        }
                    }
                }
                _ => {}
            }
        }
        self.info.collided_uavs = self.collided.iter().filter(|&&c| c).count();

        self.info.coverage_steps += self.covering.iter().filter(|&&c| c > 0).count();
        let completed = self.world.targets_mut().apply_coverage(&self.covering);
        self.info.targets_completed += completed;
        (terms, completed)
    }
}
