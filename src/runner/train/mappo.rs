//! `rally train-mappo`'s loop: MAPPO updates of a goal policy (`mappo.method`: plain `mappo` or
//! `cihrl-consensus`), each update one rollout of `mappo.episodes_per_update` whole episodes run
//! in parallel with goals sampled from the current actor, then `mappo.epochs` minibatch passes.
//! Every `test_interval` updates the greedy policy runs on the fixed test seeds and the
//! checkpoint is written. A fresh run first measures uniformly random goals and the untrained
//! greedy policy on the same seeds (the baselines a trained network must beat).
//!
//! Every draw comes from a stream named by the episode or update index, so a run resumed from a
//! checkpoint continues exactly as if never stopped. The run directory holds `config.toml`,
//! `NAME.safetensors` + `NAME.toml` (what `policy.mappo_checkpoint` /
//! `policy.consensus_checkpoint` load), `adam.safetensors`, `metrics.csv` (one row per update),
//! `curve.png` and `train_state.json` (the summary, written last: the commit point).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::env::{EpisodeReturn, StepOutcome, SwarmEnv};
use crate::fsio::write_atomic;
use crate::learn::{MappoEpisode, MappoStats, MappoTrainer};
use crate::policy::{MappoHeader, MappoNet, MappoPolicy, PolicyConfig, PolicyKind, run_scale};
use crate::record::{Curve, plot_curves};
use crate::rng::{Stream, substream};

use super::q::{TEST_SEEDS, TRAIN_SEEDS};
use crate::runner::run::episode::{EpisodeObserver, EpisodeResult, run_episode};
use crate::runner::run::setup::RunSetup;

/// How to run a training (what the config does not say).
#[derive(Clone, Debug, Default)]
pub struct MappoOptions {
    /// Updates in total; `None` = `mappo.updates`.
    pub updates: Option<usize>,
    /// The run directory.
    pub out: PathBuf,
    /// Continue the checkpoint in `out`.
    pub resume: bool,
    /// Print a line per test on stderr.
    pub verbose: bool,
}

/// One row of `metrics.csv` (one per update).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MappoRow {
    /// Update number, from 1.
    pub update: u64,
    /// Training episodes so far.
    pub episodes: u64,
    /// Decision steps (rounds of the whole swarm) so far.
    pub decision_steps: u64,
    /// Mean episode return of this update's rollout (unscaled).
    pub train_return: f64,
    /// Mean return of the greedy policy on the test seeds (`null` between tests).
    #[serde(with = "super::q_summary::nan_as_null")]
    pub test_return: f64,
    /// Surrogate loss.
    pub policy_loss: f64,
    /// Value loss.
    pub value_loss: f64,
    /// Entropy of the goal distribution, in nats.
    pub entropy: f64,
    /// Consensus cross-entropy (0 for plain MAPPO).
    pub consensus_loss: f64,
    /// Approximate KL.
    pub approx_kl: f64,
    /// Fraction of clipped ratios.
    pub clip_frac: f64,
    /// Explained variance of the critic.
    #[serde(with = "super::q_summary::nan_as_null")]
    pub explained_variance: f64,
    /// Gradient norm before clipping.
    pub grad_norm: f64,
}

/// The run's summary (`train_state.json`), also what `--resume` reads.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MappoSummary {
    /// "mappo" or "cihrl-consensus".
    pub method: String,
    /// Test return of uniformly random goals.
    pub random_return: f64,
    /// Test return of the untrained greedy policy.
    pub initial_return: f64,
    /// Test return at the last test.
    pub final_return: f64,
    /// Every metrics row.
    pub rows: Vec<MappoRow>,
    /// Wall-clock seconds of training (not a result: differs run to run).
    pub wall_seconds: f64,
}

/// The checkpoint of `method` in a run directory.
pub fn mappo_checkpoint(out: &Path, method: crate::policy::MappoMethod) -> PathBuf {
    out.join(format!("{}.safetensors", method.name()))
}

/// Sums each decision window's reward and keeps the final state.
#[derive(Default)]
struct Windows {
    sums: Vec<f64>,
    steps: Vec<usize>,
    final_state: Vec<f32>,
}

impl EpisodeObserver for Windows {
    fn on_decision(&mut self, _env: &SwarmEnv, _d: &[crate::policy::Decision]) {
        self.sums.push(0.0);
        self.steps.push(0);
    }

    fn on_step(&mut self, _env: &SwarmEnv, outcome: &StepOutcome) {
        if let (Some(s), Some(k)) = (self.sums.last_mut(), self.steps.last_mut()) {
            *s += outcome.reward;
            *k += 1;
        }
    }

    fn on_finish(&mut self, env: &SwarmEnv, _result: &EpisodeResult) {
        env.state_vector(&mut self.final_state);
    }
}

struct Run<'a> {
    cfg: &'a Config,
    setup: RunSetup,
}

impl Run<'_> {
    /// One sampled training episode `j`: its return and what the trainer needs.
    fn train_episode(&self, net: &std::sync::Arc<MappoNet>, j: u64) -> (f64, MappoEpisode) {
        let rng = substream(self.cfg.seed, Stream::Learn, 4_000_000_000 + j);
        let mut policy = MappoPolicy::new(net.clone(), run_scale(self.setup.env())).sampling(rng);
        let mut pursuer = self.setup.pursuers().make();
        let mut w = Windows::default();
        let seed = self.cfg.seed.wrapping_add(TRAIN_SEEDS + j);
        let r = run_episode(self.setup.env(), &mut policy, pursuer.as_mut(), seed, &mut w);
        let scale = self.cfg.mappo.reward_scale;
        let window_mean = self.cfg.reward.episode_return == EpisodeReturn::WindowMean;
        let rewards = w
            .sums
            .iter()
            .zip(&w.steps)
            .map(|(&s, &k)| (if window_mean { s / k.max(1) as f64 } else { s } * scale) as f32)
            .collect();
        (r.reward, MappoEpisode { steps: policy.steps, rewards, final_state: w.final_state })
    }

    /// Mean return on the test seeds, greedy (or with uniformly random goals).
    fn test(&self, net: &std::sync::Arc<MappoNet>, random: bool) -> f64 {
        let n = self.cfg.mappo.test_episodes;
        let total: f64 = self.setup.pool().install(|| {
            (0..n as u64)
                .into_par_iter()
                .map(|k| {
                    let mut policy = MappoPolicy::new(net.clone(), run_scale(self.setup.env()));
                    if random {
                        policy = policy.random(substream(self.cfg.seed, Stream::Learn, 3_000_000_000 + k));
                    }
                    let mut pursuer = self.setup.pursuers().make();
                    let seed = self.cfg.seed.wrapping_add(TEST_SEEDS + k);
                    run_episode(self.setup.env(), &mut policy, pursuer.as_mut(), seed, &mut ()).reward
                })
                .collect::<Vec<f64>>()
                .iter()
                .sum()
        });
        total / n.max(1) as f64
    }
}

/// Trains the MAPPO goal policy `cfg.mappo` names into `opts.out`; returns the summary.
pub fn train_mappo(cfg: &Config, opts: &MappoOptions) -> anyhow::Result<MappoSummary> {
    let m = &cfg.mappo;
    let total = opts.updates.unwrap_or(m.updates);
    if total == 0 {
        bail!("nothing to train: --updates 0");
    }
    std::fs::create_dir_all(&opts.out).with_context(|| format!("cannot create {}", opts.out.display()))?;
    let env = cfg.env();
    let state_dim = SwarmEnv::new(env.clone(), cfg.seed).state_dim();
    let header = MappoHeader::for_run(m.method, &env, &m.hidden, m.message_dim, state_dim);
    let mut trainer = MappoTrainer::new(m, header, substream(cfg.seed, Stream::Learn, 0))
        .context("cannot build the networks")?;
    // The trained policy is the network here: the setup's own policy is the rules reasoner.
    let mut own = cfg.clone();
    own.policy = PolicyConfig { kind: PolicyKind::Rules, ..cfg.policy.clone() };
    let run = Run { cfg, setup: RunSetup::new(&own, m.jobs, "mappo")? };
    let ckpt = mappo_checkpoint(&opts.out, m.method);
    let state_path = opts.out.join("train_state.json");
    let start = Instant::now();
    let resumed = if opts.resume {
        let text = std::fs::read_to_string(&state_path).with_context(|| {
            format!("cannot resume: no {} (was the run started with this --out?)", state_path.display())
        })?;
        let s: MappoSummary =
            serde_json::from_str(&text).with_context(|| format!("{} is damaged", state_path.display()))?;
        let bytes = std::fs::read(&ckpt).with_context(|| format!("cannot read {}", ckpt.display()))?;
        trainer
            .net
            .load_bytes(&ckpt, &bytes)
            .with_context(|| format!("cannot resume from {}", ckpt.display()))?;
        trainer.adam.load(&opts.out.join("adam.safetensors"))?;
        Some(s)
    } else {
        None
    };
    // The weights the rollouts and tests act with: a copy, refreshed after every update.
    let mut net = std::sync::Arc::new(trainer_snapshot(&trainer)?);
    let mut summary = match resumed {
        Some(s) => s,
        None => MappoSummary {
            method: m.method.name().to_string(),
            random_return: run.test(&net, true),
            initial_return: run.test(&net, false),
            final_return: f64::NAN,
            ..MappoSummary::default()
        },
    };
    let done = summary.rows.len();
    let wall0 = summary.wall_seconds;
    if opts.verbose {
        eprintln!(
            "{}: random goals {:.1}, untrained {:.1}; update {done} of {total}",
            m.method.name(),
            summary.random_return,
            summary.initial_return
        );
    }
    let per = m.episodes_per_update as u64;
    for u in done..total {
        let (returns, episodes): (Vec<f64>, Vec<MappoEpisode>) = run.setup.pool().install(|| {
            (0..per).into_par_iter().map(|k| run.train_episode(&net, u as u64 * per + k)).unzip()
        });
        let mut rng = substream(cfg.seed, Stream::Learn, (1u64 << 40) | u as u64);
        let stats = trainer.update(&episodes, &mut rng).context("a training update failed")?;
        net = std::sync::Arc::new(trainer_snapshot(&trainer)?);
        let last = summary.rows.last();
        let steps: u64 = episodes.iter().map(|e| e.steps.len() as u64).sum();
        let tested = (u + 1) % m.test_interval == 0 || u + 1 == total;
        let test_return = if tested { run.test(&net, false) } else { f64::NAN };
        let row = row_of(
            u as u64 + 1,
            last.map_or(0, |r| r.episodes) + per,
            last.map_or(0, |r| r.decision_steps) + steps,
            &returns,
            test_return,
            &stats,
        );
        if tested {
            summary.final_return = test_return;
            if opts.verbose {
                eprintln!(
                    "update {:>5} | train {:9.1} | test {:9.1} | entropy {:.3} | ev {:.2} | {:.0} s",
                    row.update,
                    row.train_return,
                    row.test_return,
                    row.entropy,
                    row.explained_variance,
                    start.elapsed().as_secs_f64()
                );
            }
        }
        summary.rows.push(row);
        if tested {
            summary.wall_seconds = wall0 + start.elapsed().as_secs_f64();
            save(cfg, &trainer, &summary, &opts.out)?;
        }
    }
    Ok(summary)
}

/// The trainer's network with its current weights, as a separate copy for the rollout threads
/// (the optimiser keeps updating its own).
fn trainer_snapshot(trainer: &MappoTrainer) -> anyhow::Result<MappoNet> {
    let net = MappoNet::new(trainer.net.header().clone(), substream(0, Stream::Learn, 0))?;
    net.store().copy_from(trainer.net.store())?;
    Ok(net)
}

fn row_of(
    update: u64,
    episodes: u64,
    decision_steps: u64,
    returns: &[f64],
    test_return: f64,
    s: &MappoStats,
) -> MappoRow {
    MappoRow {
        update,
        episodes,
        decision_steps,
        train_return: returns.iter().sum::<f64>() / returns.len().max(1) as f64,
        test_return,
        policy_loss: s.policy_loss,
        value_loss: s.value_loss,
        entropy: s.entropy,
        consensus_loss: s.consensus_loss,
        approx_kl: s.approx_kl,
        clip_frac: s.clip_frac,
        explained_variance: s.explained_variance,
        grad_norm: s.grad_norm,
    }
}

/// Checkpoint, optimiser, metrics CSV, curve and summary (written last).
fn save(cfg: &Config, trainer: &MappoTrainer, summary: &MappoSummary, out: &Path) -> anyhow::Result<()> {
    crate::fsio::write_set(out, "train_state.json", |stage| save_files(cfg, trainer, summary, stage))
        .with_context(|| format!("cannot save the checkpoint in {}", out.display()))
}

/// What [`save`] writes (as one set: a failed write leaves the previous set whole), into `out`.
fn save_files(
    cfg: &Config,
    trainer: &MappoTrainer,
    summary: &MappoSummary,
    out: &Path,
) -> anyhow::Result<()> {
    let ckpt = mappo_checkpoint(out, cfg.mappo.method);
    trainer.net.save(&ckpt).context("cannot write the checkpoint")?;
    trainer.adam.save(&out.join("adam.safetensors")).context("cannot write the optimiser state")?;
    let run = out.join(crate::runner::RunDir::CONFIG);
    write_atomic(&run, cfg.to_toml_string().as_bytes())
        .with_context(|| format!("cannot write {}", run.display()))?;
    let toml = crate::nn::checkpoint_config_path(&ckpt);
    let text = format!("{}\n{}", cfg.to_toml_string(), trainer.net.header().to_toml());
    write_atomic(&toml, text.as_bytes()).with_context(|| format!("cannot write {}", toml.display()))?;
    write_atomic(&out.join("metrics.csv"), mappo_metrics_csv(&summary.rows).as_bytes())
        .context("cannot write metrics.csv")?;
    draw_curve(&out.join("curve.png"), summary)?;
    let json = serde_json::to_string_pretty(summary)? + "\n";
    write_atomic(&out.join("train_state.json"), json.as_bytes()).context("cannot write train_state.json")?;
    Ok(())
}

/// The rows as CSV with a header line.
pub fn mappo_metrics_csv(rows: &[MappoRow]) -> String {
    let mut s = String::from(
        "update,episodes,decision_steps,train_return,test_return,policy_loss,value_loss,entropy,consensus_loss,approx_kl,clip_frac,explained_variance,grad_norm\n",
    );
    for r in rows {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            r.update,
            r.episodes,
            r.decision_steps,
            r.train_return,
            r.test_return,
            r.policy_loss,
            r.value_loss,
            r.entropy,
            r.consensus_loss,
            r.approx_kl,
            r.clip_frac,
            r.explained_variance,
            r.grad_norm
        ));
    }
    s
}

/// `curve.png`: train and test return, entropy and explained variance against episodes.
fn draw_curve(path: &Path, s: &MappoSummary) -> anyhow::Result<()> {
    let pts = |f: fn(&MappoRow) -> f64| -> Vec<(f64, f64)> {
        s.rows.iter().map(|r| (r.episodes as f64, f(r))).filter(|p| p.1.is_finite()).collect()
    };
    let flat = |v: f64| -> Vec<(f64, f64)> {
        let last = s.rows.last().map_or(1.0, |r| r.episodes as f64);
        if v.is_finite() { vec![(0.0, v), (last, v)] } else { Vec::new() }
    };
    let c = |name: &str, points| Curve { name: name.to_string(), points };
    let name = &s.method;
    let panels = [
        (
            format!("{name}: episode return"),
            "return".to_string(),
            vec![
                c("train (sampled)", pts(|r| r.train_return)),
                c("test (greedy)", pts(|r| r.test_return)),
                c("random goals", flat(s.random_return)),
            ],
        ),
        (format!("{name}: entropy"), "nats".to_string(), vec![c("entropy", pts(|r| r.entropy))]),
        (
            format!("{name}: critic"),
            "explained variance".to_string(),
            vec![c("ev", pts(|r| r.explained_variance))],
        ),
    ];
    plot_curves(path, "training episodes", &panels, (900, 900))?;
    Ok(())
}
