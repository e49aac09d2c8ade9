//! [`Config::validate`]: every section's own `check()` (each `XxxConfig` knows its ranges, see
//! [`crate::check`]), then the rules that tie sections together (the spawn box and the target
//! grid inside the arena, the formation sizes against `control.max_group`).
//!
//! Checks run in the order of the config's sections and stop at the first violation; the error
//! names the key, the value and the allowed range ([`ConfigError::Invalid`]), and
//! [`crate::config::resolve`] adds the layer that set the key.

use toml::Value;

use super::Config;
use crate::check::{Check, Invalid, fail, float_in, int_in, positive, require, within};

use super::error::{ConfigError, list};
use super::layers::to_table;

pub use crate::world::MAX_AGENTS;

/// The most random obstacles a scene may ask for (`obstacles.density` x the arena's area):
/// `scale256` has 100.
pub const MAX_OBSTACLES: usize = 1_000;

impl From<Invalid> for ConfigError {
    fn from(e: Invalid) -> Self {
        ConfigError::Invalid { key: e.key, value: e.value, rule: e.rule, from: None }
    }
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
    /// The `[llm]` file keys follow the rule of every file key (pursuer.checkpoint, the
    /// `policy.*_checkpoint` networks): a file named for a component the run does not use would
    /// be ignored without a word, so it is an error naming the key and when it is read.
    fn check_llm_files(&self) -> Check {
        use crate::llm::BackendKind;
        let (llm, asks) = (&self.llm, self.policy.kind.uses_llm());
        let files = [
            (
                "llm.local.lora",
                &llm.local.lora,
                asks && llm.backend == BackendKind::Local,
                "llm.backend = \"local\"",
            ),
            (
                "llm.replay",
                &llm.replay,
                asks && llm.backend == BackendKind::Replay,
                "llm.backend = \"replay\"",
            ),
            ("llm.prompt_dir", &llm.prompt_dir, asks, ""),
        ];
        for (key, file, used, when) in files {
            if !file.is_empty() && !used {
                let and = if when.is_empty() { String::new() } else { format!("{when} and ") };
                let rule = format!(
                    "\"\" unless {and}the policy asks an LLM (rally, one-stage, ditto, conavgpt): only then is \
                     it read (it would be ignored)"
                );
                fail(key, format!("{file:?}"), rule)?;
            }
        }
        Ok(())
    }

    /// The rules that decide whether a scene can be laid out at all, each naming its keys: the
    /// swarm fits the arena at its spawn spacing (so spawning, which falls back to a lattice,
    /// always ends), the pursuer fits inside the walls, and the obstacle field has a bounded
    /// size (placement is rejection sampling: its work grows with the square of the count).
    fn check_layout(&self) -> Check {
        let w = self.env().world;
        let (h, u) = (self.arena.half_width, &self.uav);
        let capacity = crate::world::spawn_capacity(&w);
        if u.count > capacity {
            let rule = format!(
                "at most {capacity}: the UAVs the arena (arena.half_width = {h}) holds at the spawn spacing \
                 2 uav.radius + uav.spawn_gap = {} m",
                2.0 * u.radius + u.spawn_gap
            );
            fail("uav.count", u.count, rule)?;
        }
        let p = &self.pursuer;
        if p.radius + 0.05 >= h {
            let rule =
                format!("< {} (the pursuer plus a 0.05 m margin must fit inside arena.half_width)", h - 0.05);
            fail("pursuer.radius", p.radius, rule)?;
        }
        let count = crate::world::obstacle_count(&w);
        if count > MAX_OBSTACLES {
            let rule = format!(
                "at most {MAX_OBSTACLES} obstacles on the arena: density x (2 arena.half_width)^2 = {count} \
                 (arena.half_width = {h})"
            );
            fail("obstacles.density", self.obstacles.density, rule)?;
        }
        Ok(())
    }

    /// Checks every value against its allowed range; the first violation is the error.
    ///
    /// The error's `from` is `None` here; [`crate::config::resolve`] fills in the layer.
    pub fn validate(&self) -> Result<(), ConfigError> {
        Ok(self.check()?)
    }

    fn check(&self) -> Check {
        if self.seed > i64::MAX as u64 {
            fail("seed", self.seed, format!("in [0, {}] (a TOML integer)", i64::MAX))?;
        }
        all_finite("", &Value::Table(to_table(self)))?;
        within("episode", self.episode.check())?;
        within("arena", self.arena.check())?;
        within("uav", self.uav.check())?;
        let (h, u) = (self.arena.half_width, &self.uav);
        if u.radius >= h {
            fail("uav.radius", u.radius, format!("in (0, {h}) (a UAV must fit inside arena.half_width)"))?;
        }
        if !(u.spawn_half_width > 0.0 && u.spawn_half_width + u.radius < h) {
            let rule = format!(
                "in (0, {}) (the spawn box plus a UAV radius must fit inside arena.half_width)",
                h - u.radius
            );
            fail("uav.spawn_half_width", u.spawn_half_width, rule)?;
        }
        within("pursuer", self.pursuer.check())?;
        within("obstacles", self.obstacles.check())?;
        self.check_layout()?;
        for (k, &[x, y, r]) in self.obstacles.extra.iter().enumerate() {
            let key = format!("obstacles.extra[{k}]");
            positive(&key, r)?;
            float_in(&key, x.abs().max(y.abs()), 0.0, h, true)?;
        }
        int_in("control.max_group", self.control.max_group, 1, MAX_AGENTS)?;
        let t = &self.targets;
        grid_axis("targets.xs", &t.xs, h)?;
        grid_axis("targets.ys", &t.ys, h)?;
        within("targets", t.check())?;
        // A formation must fit in one ring: C_min <= C_max.
        int_in("targets.min_members", t.min_members, 1, self.control.max_group)?;
        within("record", self.record.check())?;
        within("sitl", self.sitl.check())?;
        within("dynamics", self.dynamics.check())?;
        within("sensors", self.sensors.check())?;
        within("comm", self.comm.check())?;
        within("safety", self.safety.check())?;
        within("control", self.control.check())?;
        within("reward", self.reward.check())?;
        within("rmix", self.rmix.check())?;
        within("cihrl", self.cihrl.check())?;
        // The goal network has no role proposals to collect.
        require(
            self.cihrl.offline_episodes == 0,
            "cihrl.offline_episodes",
            self.cihrl.offline_episodes,
            "0 (LLM role proposals seed [rmix] only)",
        )?;
        within("mappo", self.mappo.check())?;
        within("policy", self.policy.check())?;
        within("llm", self.llm.check())?;
        self.check_llm_files()?;
        within("eval", self.eval.check())?;
        within("collect", self.collect.check())?;
        within("sft", self.sft.check())?;
        within("ppo", self.ppo.check())
    }
}
