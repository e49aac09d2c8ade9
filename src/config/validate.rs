//! [`Config::validate`]: the allowed range of every value, one helper per kind of check.
//!
//! Checks run in the order of the config's sections and stop at the first violation; the error
//! names the key, the value and the allowed range ([`ConfigError::Invalid`]), and
//! [`crate::config::resolve`] adds the layer that set the key.

use toml::Value;

use super::Config;
use super::error::{ConfigError, list};
use super::layers::to_table;

/// Largest swarm accepted by `uav.count`.
pub const MAX_AGENTS: usize = 4096;

type Check = Result<(), ConfigError>;

/// The error for `key = value`, which must satisfy `rule`.
fn fail(key: &str, value: impl ToString, rule: impl Into<String>) -> Check {
    Err(ConfigError::Invalid {
        key: key.to_string(),
        value: value.to_string(),
        rule: rule.into(),
        from: None,
    })
}

/// An integer in `[lo, hi]`.
fn int_in(key: &str, v: usize, lo: usize, hi: usize) -> Check {
    if (lo..=hi).contains(&v) { Ok(()) } else { fail(key, v, format!("in [{lo}, {hi}]")) }
}

/// A finite float > 0.
fn positive(key: &str, v: f64) -> Check {
    if v.is_finite() && v > 0.0 { Ok(()) } else { fail(key, v, "finite and > 0") }
}

/// A finite float >= 0.
fn non_negative(key: &str, v: f64) -> Check {
    if v.is_finite() && v >= 0.0 { Ok(()) } else { fail(key, v, "finite and >= 0") }
}

/// A float in `[lo, hi]`, or in `[lo, hi)` when `open_hi`.
fn float_in(key: &str, v: f64, lo: f64, hi: f64, open_hi: bool) -> Check {
    let ok = v >= lo && if open_hi { v < hi } else { v <= hi };
    if ok { Ok(()) } else { fail(key, v, format!("in [{lo}, {hi}{}", if open_hi { ")" } else { "]" })) }
}

/// Every float anywhere in `value` is finite.
fn all_finite(prefix: &str, value: &Value) -> Check {
    match value {
        Value::Float(f) if !f.is_finite() => fail(prefix, f, "finite"),
        Value::Table(t) => t.iter().try_for_each(|(k, v)| {
            let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
            all_finite(&key, v)
        }),
        Value::Array(a) => a.iter().try_for_each(|v| all_finite(prefix, v)),
        _ => Ok(()),
    }
}

/// A grid axis: non-empty, every value strictly inside the arena, no value twice.
fn grid_axis(key: &str, xs: &[f64], half_width: f64) -> Check {
    if xs.is_empty() {
        return fail(key, "[]", "a non-empty list");
    }
    if let Some(x) = xs.iter().find(|x| !x.is_finite() || x.abs() >= half_width) {
        let rule =
            format!("a list of values in (-{half_width}, {half_width}) (|x| < arena.half_width); {x} is not");
        return fail(key, list(xs), rule);
    }
    if let Some((i, x)) = xs.iter().enumerate().find(|(i, x)| xs[..*i].contains(x)) {
        return fail(key, list(xs), format!("a list without repeated values; {x} repeats at index {i}"));
    }
    Ok(())
}

impl Config {
    /// Checks every value against its allowed range; the first violation is the error.
    ///
    /// The error's `from` is `None` here; [`crate::config::resolve`] fills in the layer.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.seed > i64::MAX as u64 {
            fail("seed", self.seed, format!("in [0, {}] (a TOML integer)", i64::MAX))?;
        }
        all_finite("", &Value::Table(to_table(self)))?;

        let e = &self.episode;
        int_in("episode.steps", e.steps, 1, 10_000_000)?;
        int_in("episode.decision_interval", e.decision_interval, 1, 10_000_000)?;
        positive("episode.dt", e.dt)?;

        let h = self.arena.half_width;
        positive("arena.half_width", h)?;
        positive("arena.wall_thickness", self.arena.wall_thickness)?;

        let u = &self.uav;
        int_in("uav.count", u.count, 1, MAX_AGENTS)?;
        positive("uav.radius", u.radius)?;
        positive("uav.max_speed", u.max_speed)?;
        positive("uav.max_accel", u.max_accel)?;
        if !(u.spawn_half_width > 0.0 && u.spawn_half_width + u.radius < h) {
            let rule = format!(
                "in (0, {}) (the spawn box plus a UAV radius must fit inside arena.half_width)",
                h - u.radius
            );
            fail("uav.spawn_half_width", u.spawn_half_width, rule)?;
        }
        non_negative("uav.spawn_gap", u.spawn_gap)?;

        let p = &self.pursuer;
        positive("pursuer.radius", p.radius)?;
        positive("pursuer.max_speed", p.max_speed)?;
        positive("pursuer.max_accel", p.max_accel)?;
        non_negative("pursuer.spawn_min_distance", p.spawn_min_distance)?;
        int_in("pursuer.cluster_size", p.cluster_size, 1, MAX_AGENTS)?;
        positive("pursuer.cluster_link", p.cluster_link)?;
        non_negative("pursuer.chase_gain", p.chase_gain)?;
        positive("pursuer.avoid_range", p.avoid_range)?;
        non_negative("pursuer.avoid_gain", p.avoid_gain)?;

        let o = &self.obstacles;
        float_in("obstacles.density", o.density, 0.0, 0.2, false)?;
        positive("obstacles.radius", o.radius)?;
        non_negative("obstacles.target_clearance", o.target_clearance)?;
        non_negative("obstacles.spawn_clearance", o.spawn_clearance)?;
        non_negative("obstacles.min_gap", o.min_gap)?;
        for (k, &[x, y, r]) in o.extra.iter().enumerate() {
            let key = format!("obstacles.extra[{k}]");
            positive(&key, r)?;
            float_in(&key, x.abs().max(y.abs()), 0.0, h, true)?;
        }

        int_in("control.max_group", self.control.max_group, 1, MAX_AGENTS)?;
        let t = &self.targets;
        grid_axis("targets.xs", &t.xs, h)?;
        grid_axis("targets.ys", &t.ys, h)?;
        let points = t.xs.len().saturating_mul(t.ys.len());
        if !(1..=points).contains(&t.active) {
            fail("targets.active", t.active, format!("in [1, {points}] (the number of grid points)"))?;
        }
        float_in("targets.urgency_decay", t.urgency_decay, 0.0, 1.0, false)?;
        positive("targets.cover_radius", t.cover_radius)?;
        // A formation must fit in one ring: C_min <= C_max.
        int_in("targets.min_members", t.min_members, 1, self.control.max_group)?;
        positive("targets.max_formation_error", t.max_formation_error)?;

        if let Err((key, value, rule)) = self.record.check() {
            fail(key, value, rule)?;
        }
        let d = &self.dynamics;
        for (section, check) in [("dynamics.quadrotor", d.quadrotor.check()), ("dynamics.px4", d.px4.check())]
        {
            if let Err(e) = check {
                fail(&format!("{section}.{}", e.key), e.value, e.rule)?;
            }
        }

        let s = &self.sensors;
        positive("sensors.obs_radius", s.obs_radius)?;
        int_in("sensors.rays", s.rays, 1, 1024)?;
        positive("sensors.ray_range", s.ray_range)?;

        positive("comm.radius", self.comm.radius)?;
        int_in("comm.hops", self.comm.hops, 1, MAX_AGENTS)?;

        let sf = &self.safety;
        non_negative("safety.range", sf.range)?;
        non_negative("safety.margin", sf.margin)?;
        non_negative("safety.k0", sf.k0)?;
        non_negative("safety.k1", sf.k1)?;
        non_negative("safety.brake_gain", sf.brake_gain)?;
        int_in("safety.max_rows", sf.max_rows, 1, 1024)?;
        non_negative("safety.intervention_eps", sf.intervention_eps)?;

        let c = &self.control;
        positive("control.formation_radius", c.formation_radius)?;
        non_negative("control.min_slot_spacing", c.min_slot_spacing)?;
        positive("control.ring_spacing", c.ring_spacing)?;
        non_negative("control.kp", c.kp)?;
        non_negative("control.kd", c.kd)?;
        non_negative("control.pursuer_radius", c.pursuer_radius)?;
        non_negative("control.pursuer_gain", c.pursuer_gain)?;
        non_negative("control.obstacle_range", c.obstacle_range)?;
        non_negative("control.obstacle_gain", c.obstacle_gain)?;
        non_negative("control.separation_range", c.separation_range)?;
        non_negative("control.separation_gain", c.separation_gain)?;

        float_in("dynamics.point_mass.damping", self.dynamics.point_mass.damping, 0.0, 1.0, true)?;

        let r = &self.reward;
        let w = &r.weights;
        non_negative("reward.weights.formation", w.formation)?;
        non_negative("reward.weights.navigation", w.navigation)?;
        non_negative("reward.weights.completion", w.completion)?;
        non_negative("reward.weights.enemy", w.enemy)?;
        non_negative("reward.weights.collision", w.collision)?;
        positive("reward.enemy_radius", r.enemy_radius)?;
        non_negative("reward.inactive_goal_urgency", r.inactive_goal_urgency)?;

        for (section, t) in [("rmix", &self.rmix), ("cihrl", &self.cihrl)] {
            if let Err((key, value, rule)) = t.check() {
                fail(&format!("{section}.{key}"), value, rule)?;
            }
        }

        let pol = &self.policy;
        int_in("policy.roles", pol.roles, 1, 4)?;
        non_negative("policy.rules.urgency_weight", pol.rules.urgency_weight)?;
        non_negative("policy.rules.distance_weight", pol.rules.distance_weight)?;
        non_negative("policy.rules.threat_weight", pol.rules.threat_weight)?;
        positive("policy.rules.threat_radius", pol.rules.threat_radius)?;
        if let Err((key, value, rule)) = self.llm.check() {
            fail(&key, value, rule)?;
        }

        int_in("eval.episodes", self.eval.episodes, 1, 1_000_000)?;
        int_in("eval.jobs", self.eval.jobs, 0, 1024)?;

        non_negative("collect.price_prompt_per_mtok", self.collect.price_prompt_per_mtok)?;
        non_negative("collect.price_completion_per_mtok", self.collect.price_completion_per_mtok)?;
        if let Err((key, value, rule)) = self.sft.check() {
            fail(&key, value, rule)?;
        }
        let pp = &self.ppo;
        int_in("ppo.steps", pp.steps, 1, 1 << 40)?;
        int_in("ppo.envs", pp.envs, 1, 4096)?;
        int_in("ppo.jobs", pp.jobs, 0, 1024)?;
        int_in("ppo.epochs", pp.epochs, 1, 1000)?;
        int_in("ppo.minibatch", pp.minibatch, 1, 1 << 24)?;
        positive("ppo.lr", pp.lr)?;
        float_in("ppo.gamma", pp.gamma, 0.0, 1.0, false)?;
        float_in("ppo.gae_lambda", pp.gae_lambda, 0.0, 1.0, false)?;
        if !(pp.clip > 0.0 && pp.clip < 1.0) {
            fail("ppo.clip", pp.clip, "in (0, 1)")?;
        }
        non_negative("ppo.value_clip", pp.value_clip)?;
        non_negative("ppo.vf_coef", pp.vf_coef)?;
        non_negative("ppo.ent_coef", pp.ent_coef)?;
        non_negative("ppo.max_grad_norm", pp.max_grad_norm)?;
        int_in("ppo.checkpoint_every", pp.checkpoint_every, 1, 1 << 30)?;
        let n = &pp.net;
        int_in("ppo.net.neighbours", n.neighbours, 0, 64)?;
        int_in("ppo.net.rays", n.rays, 0, 64)?;
        positive("ppo.net.ray_range", n.ray_range)?;
        if n.hidden.is_empty() || n.hidden.iter().any(|&w| !(1..=4096).contains(&w)) {
            let shown = format!("{:?}", n.hidden);
            fail("ppo.net.hidden", shown, "a non-empty list of widths in [1, 4096]")?;
        }
        float_in("ppo.net.init_log_std", n.init_log_std as f64, -10.0, 2.0, false)?;
        let rw = &pp.reward;
        non_negative("ppo.reward.progress", rw.progress)?;
        non_negative("ppo.reward.near_bonus", rw.near_bonus)?;
        positive("ppo.reward.near_radius", rw.near_radius)?;
        non_negative("ppo.reward.contact_penalty", rw.contact_penalty)?;
        non_negative("ppo.reward.contact_gap", rw.contact_gap)
    }
}
