//! Parameters of the DS-CEFC world: arena, bodies, obstacles, targets, sensors and communication.
//!
//! Every default here is the value of record (docs/architecture.md, "Configuration"), and
//! `configs/default.toml` repeats them (a test asserts the two agree).

use serde::{Deserialize, Serialize};

use crate::check::{Check, fail, float_in, int_in, non_negative, positive, require};
use crate::math::Real;

/// Largest swarm accepted by `uav.count`.
pub const MAX_AGENTS: usize = 4096;

/// The largest arena, in m (half the side): a 2 km square, 100x the default.
pub const MAX_HALF_WIDTH: Real = 1_000.0;

/// The square arena, centred at the origin and closed by walls.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ArenaConfig {
    /// Half the side length, in m; the arena spans [-h, h]^2. Default 10 (a 20 x 20 m arena).
    pub half_width: Real,
    /// Wall thickness, in m (walls sit outside the arena). Default 0.5.
    pub wall_thickness: Real,
}

impl Default for ArenaConfig {
    fn default() -> Self {
        Self { half_width: 10.0, wall_thickness: 0.5 }
    }
}

/// The swarm's UAVs (discs in the plane; altitude is held by the low layer).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UavConfig {
    /// Number of UAVs n. Default 8 (the paper evaluates 8-11).
    pub count: usize,
    /// Body radius, in m. Default 0.1.
    pub radius: Real,
    /// Speed limit, in m/s. Default 1.0 (the paper's velocity range [-1, 1]).
    pub max_speed: Real,
    /// Acceleration limit per axis, in m/s^2 (the nominal controller also keeps the norm below it). Default 3.0.
    pub max_accel: Real,
    /// Half side of the spawn box centred at the origin, in m. Default 2.0 (spawn in [-2, 2]^2).
    pub spawn_half_width: Real,
    /// Minimum free gap between two spawned UAVs' surfaces, in m. Default 0.1.
    pub spawn_gap: Real,
}

impl Default for UavConfig {
    fn default() -> Self {
        Self { count: 8, radius: 0.1, max_speed: 1.0, max_accel: 3.0, spawn_half_width: 2.0, spawn_gap: 0.1 }
    }
}

/// Which policy drives the pursuer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PursuerKind {
    /// Learned: the PPO policy of `pursuer.checkpoint` (the shipped one by default), mean action.
    Ppo,
    /// Scripted: chase the centroid of the nearest cluster of >= `cluster_size` UAVs, steer around obstacles.
    Greedy,
    /// No pursuer in the arena (ablation; parked outside and ignored by rewards).
    None,
}

/// The adversarial pursuer ("enemy").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PursuerConfig {
    /// Policy of the pursuer. Default `ppo` (the shipped checkpoint).
    pub kind: PursuerKind,
    /// PPO pursuer: `"builtin"` (or `""`) for the checkpoint embedded in the binary (trained by
    /// `rally train-pursuer`, `models/pursuer.safetensors`), else the path of a `.safetensors`
    /// file with its `.toml` config beside it. Default `"builtin"`.
    pub checkpoint: String,
    /// Body radius, in m. Default 0.15.
    pub radius: Real,
    /// Speed limit, in m/s. Default 0.75 (the paper's table; its text says "twice as fast").
    pub max_speed: Real,
    /// Acceleration limit, in m/s^2. Default 3.0.
    pub max_accel: Real,
    /// Minimum spawn distance from every UAV, in m. Default 6.0.
    pub spawn_min_distance: Real,
    /// Smallest UAV cluster worth chasing. Default 3.
    pub cluster_size: usize,
    /// Linkage distance that joins UAVs into one cluster, in m. Default 3.0.
    pub cluster_link: Real,
    /// Greedy pursuer: position gain towards its aim point, in 1/s^2. Default 2.0.
    pub chase_gain: Real,
    /// Greedy pursuer: range within which obstacles and walls push it away, in m. Default 1.0.
    pub avoid_range: Real,
    /// Greedy pursuer: acceleration of that push at contact, in m/s^2. Default 4.0.
    pub avoid_gain: Real,
}

impl Default for PursuerConfig {
    fn default() -> Self {
        Self {
            kind: PursuerKind::Ppo,
            checkpoint: "builtin".to_string(),
            radius: 0.15,
            max_speed: 0.75,
            max_accel: 3.0,
            spawn_min_distance: 6.0,
            cluster_size: 3,
            cluster_link: 3.0,
            chase_gain: 2.0,
            avoid_range: 1.0,
            avoid_gain: 4.0,
        }
    }
}

/// Static disc obstacles.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObstacleConfig {
    /// Obstacles per m^2 of arena; the count is round(density * area). Default 0.03 (12 on 400 m^2).
    pub density: Real,
    /// Disc radius, in m. Default 0.4.
    pub radius: Real,
    /// Minimum distance from an obstacle's surface to any target grid point, in m. Default 1.0.
    pub target_clearance: Real,
    /// Minimum distance from an obstacle's surface to the spawn box, in m. Default 1.0.
    pub spawn_clearance: Real,
    /// Minimum free gap between two obstacles and between an obstacle and a wall, in m. Default 0.5.
    pub min_gap: Real,
    /// Hand-placed obstacles `[x, y, radius]` (m), added before the random ones, which avoid them.
    /// Default none.
    pub extra: Vec<[Real; 3]>,
}

impl Default for ObstacleConfig {
    fn default() -> Self {
        Self {
            density: 0.03,
            radius: 0.4,
            target_clearance: 1.0,
            spawn_clearance: 1.0,
            min_gap: 0.5,
            extra: Vec::new(),
        }
    }
}

/// The candidate goal grid G and the active target regions drawn from it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TargetConfig {
    /// Grid x coordinates, in m. Default [-8, 0, 8].
    pub xs: Vec<Real>,
    /// Grid y coordinates, in m. Default [-8, 0, 8]; G = xs x ys (3x3 by default).
    pub ys: Vec<Real>,
    /// Number K of simultaneously active target regions. Default 2.
    pub active: usize,
    /// The grid points [x, y] (in m) where targets appear, each one of G; empty (the default) =
    /// every grid point. CIHRL's setting draws its targets from the four corners of {-8, 0, 8}^2
    /// while its agents choose among all nine anchors.
    pub sites: Vec<[Real; 2]>,
    /// Urgency decrease per step per unit of coverage (CIHRL's w_d, Eq. 19). Default 0.003.
    pub urgency_decay: Real,
    /// What one covering formation counts towards the decay (and the completion term): its
    /// members n_k (CIHRL's TR_k = n_k, Eq. 18-19) or 1. Default `member`.
    pub decay_per: DecayPer,
    /// A formation covers a target within this distance of it, in m (CIHRL's delta_task). Default 3.0.
    pub cover_radius: Real,
    /// Which positions must lie within `cover_radius`: the formation's centroid (CIHRL, Eq. 18)
    /// or every member. Default `centroid`.
    pub cover_rule: CoverRule,
    /// Smallest group that counts as a formation (the paper's C_min). Default 3.
    pub min_members: usize,
    /// Largest formation error (Hausdorff distance to the ideal shape) that still covers, in m. Default 1.0.
    pub max_formation_error: Real,
}

impl Default for TargetConfig {
    fn default() -> Self {
        Self {
            xs: vec![-8.0, 0.0, 8.0],
            ys: vec![-8.0, 0.0, 8.0],
            active: 2,
            sites: Vec::new(),
            urgency_decay: 0.003,
            decay_per: DecayPer::Member,
            cover_radius: 3.0,
            cover_rule: CoverRule::Centroid,
            min_members: 3,
            max_formation_error: 1.0,
        }
    }
}

/// What one covering formation adds to a target's coverage count.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DecayPer {
    /// Its members n_k: a formation of 4 finishes a target in 84 steps (CIHRL Eq. 19).
    Member,
    /// 1 per formation, whatever its size (334 steps).
    Formation,
}

/// Which positions of a formation must be near a target for it to cover it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CoverRule {
    /// The centroid of the members (CIHRL Eq. 18).
    Centroid,
    /// Every member.
    AllMembers,
}

/// On-board sensing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    /// The enemy's position and velocity are in o_i when it is closer than this, in m; 0 (the
    /// default) = always, as in the paper's o_i. 3.0 is the earlier limited-sensing variant.
    pub enemy_range: Real,
    /// Number of range rays, evenly spaced from +x counter-clockwise. Default 8.
    pub rays: usize,
    /// Maximum ray range, in m (a ray that hits nothing reads this). Default 3.0.
    pub ray_range: Real,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self { enemy_range: 0.0, rays: 8, ray_range: 3.0 }
    }
}

/// Neighbour communication.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CommConfig {
    /// Two UAVs are neighbours when closer than this, in m. Default 3.0 (= delta_obs).
    pub radius: Real,
    /// Messages hop through up to this many neighbours (1 = direct neighbours only). Default 1.
    pub hops: usize,
}

impl Default for CommConfig {
    fn default() -> Self {
        Self { radius: 3.0, hops: 1 }
    }
}

/// Everything [`crate::world::World`] needs, gathered from the top-level config sections.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WorldConfig {
    /// Arena and walls.
    pub arena: ArenaConfig,
    /// UAV bodies and spawn.
    pub uav: UavConfig,
    /// Pursuer body and spawn.
    pub pursuer: PursuerConfig,
    /// Obstacle placement.
    pub obstacles: ObstacleConfig,
    /// Target grid and urgency.
    pub targets: TargetConfig,
    /// Rays and the enemy's sensing range.
    pub sensors: SensorConfig,
    /// Neighbour radius and hops.
    pub comm: CommConfig,
}

impl ArenaConfig {
    /// The first value outside its range (keys inside `[arena]`).
    pub fn check(&self) -> Check {
        positive("half_width", self.half_width)?;
        require(
            self.half_width <= MAX_HALF_WIDTH,
            "half_width",
            self.half_width,
            format!("<= {MAX_HALF_WIDTH} m"),
        )?;
        positive("wall_thickness", self.wall_thickness)
    }
}

impl UavConfig {
    /// The first value outside its range (keys inside `[uav]`; the spawn box against the arena
    /// is checked by the whole config).
    pub fn check(&self) -> Check {
        int_in("count", self.count, 1, MAX_AGENTS)?;
        positive("radius", self.radius)?;
        positive("max_speed", self.max_speed)?;
        positive("max_accel", self.max_accel)?;
        non_negative("spawn_gap", self.spawn_gap)
    }
}

impl PursuerConfig {
    /// The first value outside its range (keys inside `[pursuer]`); a checkpoint named for a
    /// pursuer that plays none would be silently ignored, so it is an error.
    pub fn check(&self) -> Check {
        let named = !(self.checkpoint.is_empty() || self.checkpoint == "builtin");
        if named && self.kind != PursuerKind::Ppo {
            let rule = "\"builtin\" (or \"\") unless pursuer.kind = \"ppo\": only then is a checkpoint read (it would be ignored)";
            fail("checkpoint", format!("{:?}", self.checkpoint), rule)?;
        }
        positive("radius", self.radius)?;
        positive("max_speed", self.max_speed)?;
        positive("max_accel", self.max_accel)?;
        non_negative("spawn_min_distance", self.spawn_min_distance)?;
        int_in("cluster_size", self.cluster_size, 1, MAX_AGENTS)?;
        positive("cluster_link", self.cluster_link)?;
        non_negative("chase_gain", self.chase_gain)?;
        positive("avoid_range", self.avoid_range)?;
        non_negative("avoid_gain", self.avoid_gain)
    }
}

impl ObstacleConfig {
    /// The first value outside its range (keys inside `[obstacles]`; the extra discs against
    /// the arena are checked by the whole config).
    pub fn check(&self) -> Check {
        float_in("density", self.density, 0.0, 0.2, false)?;
        positive("radius", self.radius)?;
        non_negative("target_clearance", self.target_clearance)?;
        non_negative("spawn_clearance", self.spawn_clearance)?;
        non_negative("min_gap", self.min_gap)
    }
}

impl TargetConfig {
    /// The grid index (row-major: y outer, x inner) of the grid point at (x, y), if it is one.
    pub fn site_index(&self, x: Real, y: Real) -> Option<usize> {
        let close = |a: Real, b: Real| (a - b).abs() <= 1e-9;
        let ix = self.xs.iter().position(|&g| close(g, x))?;
        let iy = self.ys.iter().position(|&g| close(g, y))?;
        Some(iy * self.xs.len() + ix)
    }

    /// The grid indices where targets may appear, ascending and distinct (every grid point when
    /// `sites` is empty; sites off the grid are left out, the check refuses them).
    pub fn site_ids(&self) -> Vec<usize> {
        if self.sites.is_empty() {
            return (0..self.xs.len() * self.ys.len()).collect();
        }
        let mut ids: Vec<usize> = self.sites.iter().filter_map(|&[x, y]| self.site_index(x, y)).collect();
        ids.sort_unstable();
        ids.dedup();
        ids
    }

    /// The first value outside its range (keys inside `[targets]`; the grid against the arena
    /// and the formation sizes against `[control]` are checked by the whole config).
    pub fn check(&self) -> Check {
        let points = self.xs.len().saturating_mul(self.ys.len());
        if !(1..=points).contains(&self.active) {
            fail("active", self.active, format!("in [1, {points}] (the number of grid points)"))?;
        }
        for (k, &[x, y]) in self.sites.iter().enumerate() {
            if self.site_index(x, y).is_none() {
                fail(&format!("sites[{k}]"), format!("[{x}, {y}]"), "a point of the grid xs x ys")?;
            }
        }
        let sites = if self.sites.is_empty() { points } else { self.site_ids().len() };
        if self.active > sites {
            fail("active", self.active, format!("at most the {sites} distinct target sites"))?;
        }
        float_in("urgency_decay", self.urgency_decay, 0.0, 1.0, false)?;
        positive("cover_radius", self.cover_radius)?;
        positive("max_formation_error", self.max_formation_error)
    }
}

impl SensorConfig {
    /// The first value outside its range (keys inside `[sensors]`).
    pub fn check(&self) -> Check {
        non_negative("enemy_range", self.enemy_range)?;
        int_in("rays", self.rays, 1, 1024)?;
        positive("ray_range", self.ray_range)
    }
}

impl CommConfig {
    /// The first value outside its range (keys inside `[comm]`).
    pub fn check(&self) -> Check {
        positive("radius", self.radius)?;
        int_in("hops", self.hops, 1, MAX_AGENTS)
    }
}
