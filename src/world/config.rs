//! Parameters of the DS-CEFC world: arena, bodies, obstacles, targets, sensors and communication.
//!
//! Every default here is the value of record (docs/architecture.md, "Configuration"), and
//! `configs/default.toml` repeats them (a test asserts the two agree).

use serde::{Deserialize, Serialize};

use crate::check::{Check, config_section, fail, require};
use crate::math::Real;

/// Largest swarm accepted by `uav.count`.
pub const MAX_AGENTS: usize = 4096;

/// The largest arena, in m (half the side): a 2 km square, 100x the default.
pub const MAX_HALF_WIDTH: Real = 1_000.0;

config_section! {
    /// The square arena, centred at the origin and closed by walls.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct ArenaConfig {
        /// Half the side length, in m; the arena spans [-h, h]^2. Default (a 20 x 20 m arena).
        pub half_width: Real = 10.0 => positive,
        /// Wall thickness, in m (walls sit outside the arena).
        pub wall_thickness: Real = 0.5 => positive,
    }
}

config_section! {
    /// The swarm's UAVs (discs in the plane; altitude is held by the low layer).
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct UavConfig {
        /// Number of UAVs n. Default (the paper evaluates 8-11).
        pub count: usize = 8 => int_in(1, MAX_AGENTS),
        /// Body radius, in m.
        pub radius: Real = 0.1 => positive,
        /// Speed limit, in m/s. Default (the paper's velocity range [-1, 1]).
        pub max_speed: Real = 1.0 => positive,
        /// Acceleration limit per axis, in m/s^2 (the nominal controller also keeps the norm below it).
        pub max_accel: Real = 3.0 => positive,
        /// Half side of the spawn box centred at the origin, in m. Default (spawn in [-2, 2]^2).
        pub spawn_half_width: Real = 2.0,
        /// Minimum free gap between two spawned UAVs' surfaces, in m.
        pub spawn_gap: Real = 0.1 => non_negative,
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

config_section! {
    /// The adversarial pursuer ("enemy").
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct PursuerConfig {
        /// Policy of the pursuer. Default (the shipped checkpoint).
        pub kind: PursuerKind = PursuerKind::Ppo,
        /// PPO pursuer: `"builtin"` (or `""`) for the checkpoint embedded in the binary (trained by
        /// `rally train-pursuer`, `models/pursuer.safetensors`), else the path of a `.safetensors`
        /// file with its `.toml` config beside it.
        pub checkpoint: String = "builtin".to_string(),
        /// Body radius, in m.
        pub radius: Real = 0.15 => positive,
        /// Speed limit, in m/s. Default (the paper's table; its text says "twice as fast").
        pub max_speed: Real = 0.75 => positive,
        /// Acceleration limit, in m/s^2.
        pub max_accel: Real = 3.0 => positive,
        /// Minimum spawn distance from every UAV, in m.
        pub spawn_min_distance: Real = 6.0 => non_negative,
        /// Smallest UAV cluster worth chasing.
        pub cluster_size: usize = 3 => int_in(1, MAX_AGENTS),
        /// Linkage distance that joins UAVs into one cluster, in m.
        pub cluster_link: Real = 3.0 => positive,
        /// Greedy pursuer: position gain towards its aim point, in 1/s^2.
        pub chase_gain: Real = 2.0 => non_negative,
        /// Greedy pursuer: range within which obstacles and walls push it away, in m.
        pub avoid_range: Real = 1.0 => positive,
        /// Greedy pursuer: acceleration of that push at contact, in m/s^2.
        pub avoid_gain: Real = 4.0 => non_negative,
    }
}

config_section! {
    /// Static disc obstacles.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct ObstacleConfig {
        /// Obstacles per m^2 of arena; the count is round(density * area). Default (12 on 400 m^2).
        pub density: Real = 0.03 => float_in(0.0, 0.2, false),
        /// Disc radius, in m.
        pub radius: Real = 0.4 => positive,
        /// Minimum distance from an obstacle's surface to any target grid point, in m.
        pub target_clearance: Real = 1.0 => non_negative,
        /// Minimum distance from an obstacle's surface to the spawn box, in m.
        pub spawn_clearance: Real = 1.0 => non_negative,
        /// Minimum free gap between two obstacles and between an obstacle and a wall, in m.
        pub min_gap: Real = 0.5 => non_negative,
        /// Hand-placed obstacles `[x, y, radius]` (m), added before the random ones, which avoid them.
        pub extra: Vec<[Real; 3]> = Vec::new(),
    }
}

config_section! {
    /// The candidate goal grid G and the active target regions drawn from it.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct TargetConfig {
        /// Grid x coordinates, in m.
        pub xs: Vec<Real> = vec![-8.0, 0.0, 8.0],
        /// Grid y coordinates, in m. Default; G = xs x ys (3x3 by default).
        pub ys: Vec<Real> = vec![-8.0, 0.0, 8.0],
        /// Number K of simultaneously active target regions.
        pub active: usize = 2,
        /// The grid points [x, y] (in m) where targets appear, each one of G; empty (the default) =
        /// every grid point. CIHRL's setting draws its targets from the four corners of {-8, 0, 8}^2
        /// while its agents choose among all nine anchors.
        pub sites: Vec<[Real; 2]> = Vec::new(),
        /// Urgency decrease per step per unit of coverage (CIHRL's w_d, Eq. 19).
        pub urgency_decay: Real = 0.003 => float_in(0.0, 1.0, false),
        /// What one covering formation counts towards the decay (and the completion term): its
        /// members n_k (CIHRL's TR_k = n_k, Eq. 18-19) or 1.
        pub decay_per: DecayPer = DecayPer::Member,
        /// A formation covers a target within this distance of it, in m (CIHRL's delta_task).
        pub cover_radius: Real = 3.0 => positive,
        /// Which positions must lie within `cover_radius`: the formation's centroid (CIHRL, Eq. 18)
        /// or every member.
        pub cover_rule: CoverRule = CoverRule::Centroid,
        /// Smallest group that counts as a formation (the paper's C_min).
        pub min_members: usize = 3,
        /// Largest formation error (Hausdorff distance to the ideal shape) that still covers, in m.
        pub max_formation_error: Real = 1.0 => positive,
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

config_section! {
    /// On-board sensing.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct SensorConfig {
        /// The enemy's position and velocity are in o_i when it is closer than this, in m; 0 (the
        /// default) = always, as in the paper's o_i. 3.0 is the earlier limited-sensing variant.
        pub enemy_range: Real = 0.0 => non_negative,
        /// Number of range rays, evenly spaced from +x counter-clockwise.
        pub rays: usize = 8 => int_in(1, 1024),
        /// Maximum ray range, in m (a ray that hits nothing reads this).
        pub ray_range: Real = 3.0 => positive,
    }
}

config_section! {
    /// Neighbour communication.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct CommConfig {
        /// Two UAVs are neighbours when closer than this, in m. Default (= delta_obs).
        pub radius: Real = 3.0 => positive,
        /// Messages hop through up to this many neighbours (1 = direct neighbours only).
        pub hops: usize = 1 => int_in(1, MAX_AGENTS),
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
        self.check_fields()?;
        require(
            self.half_width <= MAX_HALF_WIDTH,
            "half_width",
            self.half_width,
            format!("<= {MAX_HALF_WIDTH} m"),
        )?;
        Ok(())
    }
}

impl UavConfig {
    /// The first value outside its range (keys inside `[uav]`; the spawn box against the arena
    /// is checked by the whole config).
    pub fn check(&self) -> Check {
        self.check_fields()
    }
}

impl PursuerConfig {
    /// The first value outside its range (keys inside `[pursuer]`); a checkpoint named for a
    /// pursuer that plays none would be silently ignored, so it is an error.
    pub fn check(&self) -> Check {
        self.check_fields()?;
        let named = !(self.checkpoint.is_empty() || self.checkpoint == "builtin");
        if named && self.kind != PursuerKind::Ppo {
            let rule = "\"builtin\" (or \"\") unless pursuer.kind = \"ppo\": only then is a checkpoint read (it would be ignored)";
            fail("checkpoint", format!("{:?}", self.checkpoint), rule)?;
        }
        Ok(())
    }
}

impl ObstacleConfig {
    /// The first value outside its range (keys inside `[obstacles]`; the extra discs against
    /// the arena are checked by the whole config).
    pub fn check(&self) -> Check {
        self.check_fields()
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
        self.check_fields()?;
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
        Ok(())
    }
}

impl SensorConfig {
    /// The first value outside its range (keys inside `[sensors]`).
    pub fn check(&self) -> Check {
        self.check_fields()
    }
}

impl CommConfig {
    /// The first value outside its range (keys inside `[comm]`).
    pub fn check(&self) -> Check {
        self.check_fields()
    }
}
