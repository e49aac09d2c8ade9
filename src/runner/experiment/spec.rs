//! The experiment file (`configs/experiments/*.toml`): a declared sweep of arms, each a config
//! (policy, backend, roles, agents, scenario, dynamics, any `--set`) run on the same seeds, and the
//! figures to draw.
//!
//! ```toml
//! name = "agents"
//! description = "swarm size 8 .. 24 under the rally policy"
//! episodes = 30                 # per arm; `--episodes` overrides
//! seed = 0                      # episode k of every arm runs seed + k (common random numbers)
//! baseline = "n8"               # paired differences are taken against this arm (default: the first)
//! metrics = ["reward", "threat_time"]   # rows of the report (default: every metric)
//! set = ["policy.kind=rally"]   # applied to every arm, before the arm's own keys
//!
//! [[arms]]
//! name = "n8"
//! agents = 8                    # sugar for uav.count; also policy, backend, roles, dynamics, scenario
//! set = ["safety.enabled=false"]
//!
//! [[figures]]
//! kind = "box"                  # one box plot per metric, one box per arm
//! metrics = ["reward"]
//! [[figures]]
//! kind = "curve"                # metric mean (95% CI bars) against a config key of the arms
//! x = "uav.count"
//! metrics = ["reward"]
//! ```
//!
//! A training sweep (`train = "rmix"` or `"cihrl"`) runs `train_seeds` independent trainings per
//! arm instead of episodes: run k of every arm has config seed `seed + k`, and its metrics are
//! those of [`TRAIN_METRICS`] (final, best and mean greedy test return, ...):
//!
//! ```toml
//! name = "mixer"
//! train = "rmix"
//! train_seeds = 3               # default 3
//! set = ["rmix.t_max=6000"]
//! [[arms]]
//! name = "vdn"
//! set = ["rmix.mixer=\"vdn\""]
//! ```
//!
//! An arm's layers, later wins: defaults <- its scenario <- the experiment's `config` files <- the
//! arm's `config` files <- the command line's `--config` files <- the experiment's `set` <- the
//! arm's sugar and `set` <- (`eval_set`, for the evaluation of a MAPPO sweep) <- the command
//! line's `--set` and LLM flags (every file comes before every `set`).

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use serde::Deserialize;

use crate::config::{Config, Layers, Sugar, resolve};
use crate::policy::ActionKind;
use crate::runner::METRICS;

use crate::learn::RmixConfig;

/// One arm of a sweep.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmSpec {
    /// Name in tables, figures and file names (letters, digits, `-`, `_`, `.`).
    pub name: String,
    /// Scenario: built-in name or path.
    pub scenario: Option<String>,
    /// `policy.kind`.
    pub policy: Option<String>,
    /// `llm.backend`.
    pub backend: Option<String>,
    /// `policy.roles`.
    pub roles: Option<i64>,
    /// `uav.count`.
    pub agents: Option<i64>,
    /// `dynamics.kind`.
    pub dynamics: Option<String>,
    /// Config files layered for this arm (relative to the experiment file).
    #[serde(default)]
    pub config: Vec<PathBuf>,
    /// `key=value` overrides, as `--set` takes them.
    #[serde(default)]
    pub set: Vec<String>,
    /// Published values of this arm's metrics (`[arms.reference]`, metric = number, e.g. a
    /// paper's table): the report sets each beside the arm's mean, CI and their ratio.
    #[serde(default)]
    pub reference: std::collections::BTreeMap<String, f64>,
}

/// What a figure shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FigureKind {
    /// Per metric, one box (median, quartiles, 1.5 IQR whiskers) per arm.
    Box,
    /// Per metric, the mean with its 95% CI against the arms' value of config key `x`.
    Curve,
}

/// One declared figure.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FigureSpec {
    /// Box or curve.
    pub kind: FigureKind,
    /// Metrics drawn (one file each); default: the experiment's metrics.
    #[serde(default)]
    pub metrics: Vec<String>,
    /// For curves: the dotted config key on the x axis (a number in every arm's config).
    pub x: Option<String>,
}

/// What a training sweep trains.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(try_from = "String")]
pub enum TrainKind {
    /// `rally train-rmix`: the RMIX (or VDN) role network, keys in `[rmix]`.
    Rmix,
    /// `rally train-cihrl`: the CIHRL goal network, keys in `[cihrl]`.
    Cihrl,
    /// `rally train-mappo`: a MAPPO goal policy (`mappo.method`), keys in `[mappo]`; each run is
    /// then evaluated on the sweep's `episodes`.
    Mappo,
}

impl TrainKind {
    /// What the trained network chooses.
    pub fn action_kind(self) -> ActionKind {
        match self {
            TrainKind::Rmix => ActionKind::Roles,
            TrainKind::Cihrl | TrainKind::Mappo => ActionKind::Goals,
        }
    }

    /// "rmix" or "cihrl" (also the config section of the trainer's keys).
    pub fn name(self) -> &'static str {
        match self {
            TrainKind::Rmix => "rmix",
            TrainKind::Cihrl => "cihrl",
            TrainKind::Mappo => "mappo",
        }
    }
}

impl TryFrom<String> for TrainKind {
    type Error = String;

    fn try_from(s: String) -> Result<Self, String> {
        match s.as_str() {
            "rmix" => Ok(TrainKind::Rmix),
            "cihrl" => Ok(TrainKind::Cihrl),
            "mappo" => Ok(TrainKind::Mappo),
            _ => Err(format!("train = {s:?}: expected \"rmix\", \"cihrl\" or \"mappo\"")),
        }
    }
}

/// A parsed experiment file.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentSpec {
    /// Short name (the default output directory is `runs/experiment-NAME`).
    pub name: String,
    /// One line on what is measured.
    #[serde(default)]
    pub description: String,
    /// Episodes per arm. Default 30. Training sweeps: unused, except by `train = "mappo"`, which
    /// evaluates every trained network on this many episodes.
    #[serde(default = "default_episodes")]
    pub episodes: usize,
    /// Makes this a training sweep: every arm is a training run config of this trainer.
    pub train: Option<TrainKind>,
    /// Training sweeps: independent training runs per arm, run k with seed `seed + k`. Default 3.
    pub train_seeds: Option<usize>,
    /// Base seed shared by every arm. Default 0.
    #[serde(default)]
    pub seed: u64,
    /// `train = "mappo"` only: run k trains with config seed `train_seed + k` (its evaluation
    /// still runs the episode seeds `seed`, `seed + 1`, ...). Default: `seed`.
    pub train_seed: Option<u64>,
    /// The arm others are compared against. Default: the first.
    pub baseline: Option<String>,
    /// Metrics in the report. Default: all of [`METRICS`] ([`TRAIN_METRICS`] for a training sweep).
    #[serde(default)]
    pub metrics: Vec<String>,
    /// Config files layered under every arm (relative to the experiment file).
    #[serde(default)]
    pub config: Vec<PathBuf>,
    /// `key=value` overrides for every arm.
    #[serde(default)]
    pub set: Vec<String>,
    /// `train = "mappo"` only: `key=value` overrides for the evaluation of the trained networks,
    /// after the arm's keys (e.g. a test obstacle density other than the training one).
    #[serde(default)]
    pub eval_set: Vec<String>,
    /// The arms, in report order.
    pub arms: Vec<ArmSpec>,
    /// The figures.
    #[serde(default)]
    pub figures: Vec<FigureSpec>,
}

fn default_episodes() -> usize {
    30
}

/// Training runs per arm when the file does not say.
const DEFAULT_TRAIN_SEEDS: usize = 3;

/// The command line's share of every arm's layers.
#[derive(Clone, Debug, Default)]
pub struct CliLayers {
    /// `--config` files.
    pub files: Vec<PathBuf>,
    /// `--set` overrides.
    pub sets: Vec<String>,
    /// LLM flags and the like, applied last.
    pub sugar: Vec<Sugar>,
}

/// An arm resolved: its name, layers and validated config.
#[derive(Clone, Debug)]
pub struct Arm {
    /// The arm's name.
    pub name: String,
    /// The resolved config (with `seed` and `eval.episodes` of the experiment).
    pub config: Config,
    /// `train = "mappo"`: the config its trained networks are evaluated under (`eval_set` on top).
    pub eval_config: Option<Config>,
}

impl ExperimentSpec {
    /// Reads and checks an experiment file; errors name the file.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read the experiment file {}", path.display()))?;
        Self::parse(&text).with_context(|| format!("experiment file {}", path.display()))
    }

    /// Parses and checks an experiment's text.
    pub fn parse(text: &str) -> anyhow::Result<Self> {
        let mut spec: ExperimentSpec = toml::from_str(text).map_err(|e| {
            anyhow::anyhow!("{}", e.message().lines().next().unwrap_or("invalid TOML").trim())
        })?;
        if spec.arms.is_empty() {
            bail!("no [[arms]]: nothing to run");
        }
        if spec.episodes == 0 {
            bail!("episodes is 0: nothing to run");
        }
        for (k, arm) in spec.arms.iter().enumerate() {
            if !valid_name(&arm.name) {
                bail!(
                    "arm {}: name `{}` must be letters, digits, `-`, `_` or `.` (not only dots)",
                    k + 1,
                    arm.name
                );
            }
            if spec.arms[..k].iter().any(|a| a.name == arm.name) {
                bail!("arm `{}` is declared twice", arm.name);
            }
        }
        if let Some(b) = &spec.baseline
            && !spec.arms.iter().any(|a| &a.name == b)
        {
            bail!("baseline `{b}` is not one of the arms");
        }
        match (spec.train, spec.train_seeds) {
            (None, Some(_)) => {
                bail!("train_seeds is for training sweeps: add `train = \"rmix\"` (or \"cihrl\")")
            }
            (Some(_), Some(0)) => bail!("train_seeds is 0: nothing to run"),
            _ => {}
        }
        if (!spec.eval_set.is_empty() || spec.train_seed.is_some()) && spec.train != Some(TrainKind::Mappo) {
            bail!(
                "eval_set and train_seed are for MAPPO training sweeps (`train = \"mappo\"`), which evaluate what they train"
            );
        }
        let known = spec.metric_table();
        if spec.metrics.is_empty() {
            spec.metrics = known.iter().map(|(m, _)| m.to_string()).collect();
        }
        for m in spec.metrics.iter().chain(spec.figures.iter().flat_map(|f| &f.metrics)) {
            if !known.iter().any(|(name, _)| name == m) {
                let names: Vec<&str> = known.iter().map(|(n, _)| *n).collect();
                let what = if known == TRAIN_METRICS { "metric of a training sweep" } else { "metric" };
                bail!("unknown {what} `{m}` (known: {})", names.join(", "));
            }
        }
        for a in &spec.arms {
            for (m, v) in &a.reference {
                if !spec.metrics.contains(m) {
                    bail!("arm {}: reference `{m}` is not one of the experiment's metrics", a.name);
                }
                if !v.is_finite() || *v == 0.0 {
                    bail!("arm {}: reference {m} = {v} (a finite, non-zero published value)", a.name);
                }
            }
        }
        for f in &spec.figures {
            if f.kind == FigureKind::Curve && f.x.is_none() {
                bail!("a curve figure needs `x`, the config key on its x axis (e.g. \"uav.count\")");
            }
        }
        Ok(spec)
    }

    /// The metrics this sweep can report: [`TRAIN_METRICS`] for a training sweep, else [`METRICS`].
    /// A MAPPO sweep reports the evaluation of its networks: [`METRICS`].
    pub fn metric_table(&self) -> &'static [(&'static str, &'static str)] {
        match self.train {
            Some(TrainKind::Rmix | TrainKind::Cihrl) => TRAIN_METRICS,
            Some(TrainKind::Mappo) | None => METRICS,
        }
    }

    /// Training runs per arm (`train_seeds`, default 3).
    pub fn train_seeds(&self) -> usize {
        self.train_seeds.unwrap_or(DEFAULT_TRAIN_SEEDS)
    }

    /// The name of the baseline arm.
    pub fn baseline(&self) -> &str {
        self.baseline.as_deref().unwrap_or(&self.arms[0].name)
    }

    /// Resolves every arm's config; `base_dir` anchors relative config paths, `episodes` and
    /// `seed` override the file's when given.
    pub fn resolve_arms(
        &self,
        base_dir: &Path,
        cli: &CliLayers,
        episodes: Option<usize>,
        seed: Option<u64>,
    ) -> anyhow::Result<Vec<Arm>> {
        let anchor = |p: &PathBuf| if p.is_absolute() { p.clone() } else { base_dir.join(p) };
        self.arms
            .iter()
            .map(|arm| {
                let mut sets = self.set.clone();
                let mut sugar = |key: &str, value: String| sets.push(format!("{key}={value}"));
                if let Some(p) = &arm.policy {
                    sugar("policy.kind", toml_str(p));
                }
                if let Some(b) = &arm.backend {
                    sugar("llm.backend", toml_str(b));
                }
                if let Some(r) = arm.roles {
                    sugar("policy.roles", r.to_string());
                }
                if let Some(n) = arm.agents {
                    sugar("uav.count", n.to_string());
                }
                if let Some(d) = &arm.dynamics {
                    sugar("dynamics.kind", toml_str(d));
                }
                sets.extend(arm.set.iter().cloned());
                sets.push(format!("seed={}", seed.unwrap_or(self.seed)));
                sets.push(format!("eval.episodes={}", episodes.unwrap_or(self.episodes)));
                let mut eval_sets = sets.clone();
                eval_sets.extend(self.eval_set.iter().cloned());
                sets.extend(cli.sets.iter().cloned());
                eval_sets.extend(cli.sets.iter().cloned());
                let layers = |sets: Vec<String>| Layers {
                    scenario: arm.scenario.clone(),
                    files: self
                        .config
                        .iter()
                        .chain(&arm.config)
                        .map(anchor)
                        .chain(cli.files.clone())
                        .collect(),
                    sets,
                    sugar: cli.sugar.clone(),
                };
                let config = resolve(&layers(sets)).with_context(|| format!("arm `{}`", arm.name))?;
                let eval_config = match self.train {
                    Some(TrainKind::Mappo) => Some(
                        resolve(&layers(eval_sets))
                            .with_context(|| format!("arm `{}`, eval_set", arm.name))?,
                    ),
                    _ => None,
                };
                Ok(Arm { name: arm.name.clone(), config, eval_config })
            })
            .collect()
    }
}

/// A TOML string literal.
fn toml_str(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

/// A name that is safe as a file name: letters, digits, `-`, `_`, `.`, not only dots (`.`, `..`
/// would name a directory outside the arm's own).
fn valid_name(name: &str) -> bool {
    name.chars().any(|c| c != '.')
        && name.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
}

/// The value of dotted `key` in `config` as a number, if it is one.
pub fn config_number(config: &Config, key: &str) -> Option<f64> {
    let value = toml::Value::try_from(config).ok()?;
    let leaf = key.split('.').try_fold(&value, |v, k| v.get(k))?;
    match leaf {
        toml::Value::Integer(i) => Some(*i as f64),
        toml::Value::Float(f) => Some(*f),
        toml::Value::Boolean(b) => Some(f64::from(u8::from(*b))),
        _ => None,
    }
}

/// The metrics of one training run, in table order, with what each one is.
pub const TRAIN_METRICS: &[(&str, &str)] = &[
    ("final_return", "greedy test return at the end of training (mean episode reward on the test seeds)"),
    ("best_return", "best greedy test return over the run's test points, the untrained one included"),
    ("mean_return", "mean greedy test return over the test points after the start (area under the curve)"),
    ("initial_return", "greedy test return of the untrained network"),
    ("random_return", "test return of uniformly random actions"),
    ("final_td_loss", "mean TD loss over the last test interval (scaled rewards)"),
];

/// The `[rmix]` or `[cihrl]` section a Q training sweep trains with (a MAPPO sweep has none:
/// its keys are `[mappo]`, run by `mappo_sweep`).
pub(super) fn trainer(cfg: &Config, kind: TrainKind) -> &RmixConfig {
    match kind {
        TrainKind::Rmix => &cfg.rmix,
        TrainKind::Cihrl | TrainKind::Mappo => &cfg.cihrl,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO: &str = r#"
name = "t"
episodes = 2
seed = 5
set = ["episode.steps=100"]
[[arms]]
name = "a"
agents = 9
[[arms]]
name = "b"
policy = "rally"
set = ["safety.enabled=false"]
"#;

    #[test]
    fn arms_layer_in_the_documented_order() {
        let spec = ExperimentSpec::parse(TWO).unwrap();
        assert_eq!(spec.baseline(), "a");
        assert_eq!(spec.metrics.len(), METRICS.len());
        let cli = CliLayers { sets: vec!["uav.count=10".into()], ..CliLayers::default() };
        let arms = spec.resolve_arms(Path::new("."), &cli, Some(3), None).unwrap();
        let (a, b) = (&arms[0].config, &arms[1].config);
        // The command line's --set wins over the arm's sugar.
        assert_eq!((a.uav.count, b.uav.count), (10, 10));
        assert_eq!((a.seed, a.eval.episodes, a.episode.steps), (5, 3, 100));
        assert_eq!(b.policy.kind.name(), "rally");
        assert!(a.safety.enabled && !b.safety.enabled);
        assert_eq!(config_number(b, "uav.count"), Some(10.0));
        assert_eq!(config_number(b, "safety.enabled"), Some(0.0));
    }

    #[test]
    fn a_mappo_sweep_reports_evaluation_metrics_and_evaluates_under_eval_set() {
        let text = "name = \"m\"\ntrain = \"mappo\"\nseed = 70\ntrain_seed = 3\nset = [\"obstacles.density=0.03\"]\neval_set = [\"obstacles.density=0.05\"]\n[[arms]]\nname = \"a\"\n[[arms]]\nname = \"b\"";
        let spec = ExperimentSpec::parse(text).unwrap();
        assert_eq!((spec.train, spec.train_seeds(), spec.train_seed), (Some(TrainKind::Mappo), 3, Some(3)));
        assert_eq!(spec.metrics.len(), METRICS.len(), "a MAPPO sweep reports what its networks score");
        let cli = CliLayers { sets: vec!["uav.count=6".into()], ..CliLayers::default() };
        let arms = spec.resolve_arms(Path::new("."), &cli, Some(4), None).unwrap();
        let eval = arms[0].eval_config.as_ref().expect("a MAPPO sweep resolves an evaluation config");
        assert_eq!((arms[0].config.obstacles.density, eval.obstacles.density), (0.03, 0.05));
        // The command line still wins over eval_set's neighbours, and both share seed and episodes.
        assert_eq!((eval.uav.count, eval.seed, eval.eval.episodes), (6, 70, 4));
        let q = ExperimentSpec::parse(
            &text
                .replace("mappo", "rmix")
                .replace("train_seed = 3\n", "")
                .replace("eval_set = [\"obstacles.density=0.05\"]\n", ""),
        )
        .unwrap();
        assert!(
            q.resolve_arms(Path::new("."), &CliLayers::default(), None, None).unwrap()[0]
                .eval_config
                .is_none()
        );
    }

    /// Training sweeps: what a bad `train`, `train_seeds` or metric says.
    const TRAIN_CASES: [(&str, &str); 6] = [
        (
            "name = \"x\"\ntrain = \"ppo\"\n[[arms]]\nname = \"a\"",
            "train = \"ppo\": expected \"rmix\", \"cihrl\" or \"mappo\"",
        ),
        (
            "name = \"x\"\ntrain = \"rmix\"\neval_set = [\"seed=1\"]\n[[arms]]\nname = \"a\"",
            "eval_set and train_seed are for MAPPO training sweeps",
        ),
        ("name = \"x\"\ntrain_seed = 4\n[[arms]]\nname = \"a\"", "eval_set and train_seed are for MAPPO"),
        ("name = \"x\"\ntrain_seeds = 2\n[[arms]]\nname = \"a\"", "train_seeds is for training sweeps"),
        ("name = \"x\"\ntrain = \"rmix\"\ntrain_seeds = 0\n[[arms]]\nname = \"a\"", "train_seeds is 0"),
        (
            "name = \"x\"\ntrain = \"rmix\"\nmetrics = [\"reward\"]\n[[arms]]\nname = \"a\"",
            "unknown metric of a training sweep `reward` (known: final_return, ",
        ),
    ];

    #[test]
    fn a_training_sweep_reports_training_metrics_and_runs_three_seeds_by_default() {
        let text = "name = \"m\"\ntrain = \"cihrl\"\nseed = 7\n[[arms]]\nname = \"a\"\nset = [\"cihrl.mixer=\\\"vdn\\\"\"]\n[[arms]]\nname = \"b\"";
        let spec = ExperimentSpec::parse(text).unwrap();
        assert_eq!((spec.train, spec.train_seeds()), (Some(TrainKind::Cihrl), 3));
        assert_eq!(spec.train.unwrap().action_kind(), ActionKind::Goals);
        let names: Vec<&str> = TRAIN_METRICS.iter().map(|(m, _)| *m).collect();
        assert_eq!(spec.metrics, names);
        let arms = spec.resolve_arms(Path::new("."), &CliLayers::default(), None, None).unwrap();
        assert_eq!((arms[0].config.cihrl.mixer.name(), arms[1].config.cihrl.mixer.name()), ("vdn", "rmix"));
        assert_eq!(arms[0].config.seed, 7);
        // An evaluation sweep's metrics stay the episode metrics.
        assert_eq!(ExperimentSpec::parse(TWO).unwrap().metric_table().len(), METRICS.len());
    }

    #[test]
    fn bad_files_say_what_is_wrong() {
        let cases = [
            ("name = \"x\"\narms = []", "no [[arms]]"),
            ("name = \"x\"\n[[arms]]\nname = \"a b\"", "name `a b`"),
            ("name = \"x\"\n[[arms]]\nname = \"..\"", "name `..`"),
            ("name = \"x\"\n[[arms]]\nname = \"a\"\n[[arms]]\nname = \"a\"", "declared twice"),
            ("name = \"x\"\nbaseline = \"z\"\n[[arms]]\nname = \"a\"", "baseline `z`"),
            ("name = \"x\"\nmetrics = [\"speed\"]\n[[arms]]\nname = \"a\"", "unknown metric `speed`"),
            (
                "name = \"x\"\nmetrics = [\"reward\"]\n[[arms]]\nname = \"a\"\nreference = { danger_time = 4.46 }",
                "arm a: reference `danger_time` is not one of the experiment's metrics",
            ),
            ("name = \"x\"\n[[arms]]\nname = \"a\"\nagnets = 3", "unknown field `agnets`"),
            ("name = \"x\"\n[[arms]]\nname = \"a\"\n[[figures]]\nkind = \"curve\"", "needs `x`"),
        ];
        for (text, want) in cases.into_iter().chain(TRAIN_CASES) {
            let err = format!("{:#}", ExperimentSpec::parse(text).unwrap_err());
            assert!(err.contains(want), "{text:?}: {err}");
        }
        let spec =
            ExperimentSpec::parse("name = \"x\"\n[[arms]]\nname = \"a\"\nset = [\"uav.count=0\"]").unwrap();
        let err = format!(
            "{:#}",
            spec.resolve_arms(Path::new("."), &CliLayers::default(), None, None).unwrap_err()
        );
        assert!(err.starts_with("arm `a`: ") && err.contains("uav.count"), "{err}");
    }
}
