//! The value-decomposition training loop of `rally train-rmix` and `rally train-cihrl`
//! (Algorithm 1). Step 1, the offline experience: seed the buffer from recorded episodes
//! (`--offline LOGS`, their executed roles) and from `offline_episodes` episodes of the two-stage
//! `rally` policy whose roles are the LLM's own stage-1 proposals (the `[llm]` backend's; the
//! rules backend proposes by its rank rule). Step 2, online: alternate episodes with
//! epsilon-greedy actions (roles of the RMIX network inside `rally`, goals for CIHRL) and
//! `updates_per_episode` TD updates; every `test_interval` decision steps run the greedy policy on
//! fixed test seeds, append a metrics row, and write a checkpoint, the metrics CSV and the
//! learning-curve PNG. The first metrics row (`phase = offline`) marks the end of step 1.
//!
//! Episodes and updates run in phases on the calling thread (call it inside a one-thread rayon
//! pool to keep candle's matmuls on that thread too). Every draw comes from a seeded stream keyed
//! by the episode or update index, so a run resumed from its last checkpoint continues exactly
//! as the uninterrupted run would.

use std::path::{Path, PathBuf};

use std::time::Instant;

use anyhow::{Context, bail};

use crate::config::Config;
use crate::env::SwarmEnv;
use crate::fsio::write_atomic;
use crate::learn::{MixerKind, QLearner, QStats, ReplayBuffer, RmixConfig, side_path};
use crate::nn::{load_tensors, save_tensors};
use crate::policy::{
    ActionKind, CihrlPolicy, HighLevelPolicy, LlmPolicy, PolicyConfig, PolicyKind, QCheckpointHeader,
    RmixRoles, RoleSource, RuleRoles, run_scale, run_spec, section, task_facts,
};
use crate::rng::{Rng, Stream, substream};

use super::plot::plot_run;
use super::q_summary::{QMetricsRow, TrainSummary, metrics_csv};
use super::transitions::{TransitionCollector, expand_logs, offline_transitions};
use crate::runner::run::episode::run_episode;
use crate::runner::run::setup::RunSetup;

/// Training episodes use seeds `seed + TRAIN_SEEDS + e`, offline (LLM-role) episodes
/// `seed + OFFLINE_SEEDS + e`, test episodes `seed + TEST_SEEDS + k`: all far from the
/// evaluation seeds `seed + k`.
pub const TRAIN_SEEDS: u64 = 1_000_000;
/// See [`TRAIN_SEEDS`].
pub const TEST_SEEDS: u64 = 500_000;
/// See [`TRAIN_SEEDS`].
pub const OFFLINE_SEEDS: u64 = 2_000_000;

/// How to run a training (what the config does not say).
#[derive(Clone, Debug, Default)]
pub struct QTrainOptions {
    /// RMIX (roles) or CIHRL (goals).
    pub kind: Option<ActionKind>,
    /// Run directory: checkpoint, metrics.csv, curve.png, train_state.json.
    pub out: PathBuf,
    /// Episode logs (files or directories) whose decisions seed the buffer.
    pub offline: Vec<PathBuf>,
    /// Continue from the checkpoint in `out`.
    pub resume: bool,
    /// Print a line per test on stderr.
    pub verbose: bool,
}

/// The file names of a run directory.
pub fn checkpoint_path(out: &Path, kind: ActionKind) -> PathBuf {
    out.join(format!("{}.safetensors", section(kind)))
}

struct Trainer<'a> {
    cfg: &'a Config,
    tcfg: &'a RmixConfig,
    kind: ActionKind,
    learner: QLearner,
    /// The trainer's own policy (`rally` with rules roles for RMIX, `rules` for CIHRL) gives the
    /// LLM service; the pursuer and the environment are the run's.
    setup: RunSetup,
    policy_cfg: PolicyConfig,
}

impl Trainer<'_> {
    /// The offline phase's policy: two-stage `rally` flying the LLM's proposed roles.
    fn proposing_policy(&self) -> Option<Box<dyn HighLevelPolicy>> {
        let s = self.setup.policies().service()?;
        let cfg = PolicyConfig { roles_from: RoleSource::Llm, ..self.policy_cfg.clone() };
        Some(Box::new(LlmPolicy::new(&cfg, s.clone(), task_facts(&self.cfg.env()))))
    }

    /// One offline episode of `seed` with the LLM's roles; its reward and transitions.
    fn offline_episode(&self, seed: u64) -> Option<(f64, TransitionCollector)> {
        let mut policy = self.proposing_policy()?;
        let mut pursuer = self.setup.pursuers().make();
        let mut c = self.collector();
        let r = run_episode(self.setup.env(), policy.as_mut(), pursuer.as_mut(), seed, &mut c);
        Some((r.reward, c))
    }

    fn policy(&self, epsilon: f64, rng: Rng) -> Box<dyn HighLevelPolicy> {
        let scale = run_scale(&self.cfg.env());
        let net = self.learner.agent().clone();
        match self.setup.policies().service() {
            Some(s) => {
                let rules = RuleRoles::new(s.reasoner().clone());
                let roles = RmixRoles::new(net, scale, rules).exploring(epsilon, rng);
                let p = LlmPolicy::new(&self.policy_cfg, s.clone(), task_facts(&self.cfg.env()));
                Box::new(p.with_roles(Box::new(roles)))
            }
            None => Box::new(CihrlPolicy::new(net, scale).exploring(epsilon, rng)),
        }
    }

    fn collector(&self) -> TransitionCollector {
        let env = self.cfg.env();
        let spec = run_spec(self.kind, &env, self.cfg.policy.roles, &self.tcfg.agent);
        TransitionCollector::new(
            spec,
            run_scale(&env),
            self.cfg.policy.roles,
            self.cfg.comm.hops,
            self.tcfg.reward_scale,
        )
    }

    /// One episode of `seed`; its reward and transitions.
    fn episode(&self, seed: u64, epsilon: f64, rng: Rng) -> (f64, TransitionCollector) {
        let mut policy = self.policy(epsilon, rng);
        let mut pursuer = self.setup.pursuers().make();
        let mut c = self.collector();
        let r = run_episode(self.setup.env(), policy.as_mut(), pursuer.as_mut(), seed, &mut c);
        (r.reward, c)
    }

    /// Mean reward on the test seeds with exploration `epsilon` (0 = greedy).
    fn test(&self, epsilon: f64) -> f64 {
        let n = self.tcfg.test_nepisode.max(1);
        let total: f64 = (0..n as u64)
            .map(|k| {
                let rng = substream(self.cfg.seed, Stream::Learn, 3_000_000_000 + k);
                self.episode(self.cfg.seed.wrapping_add(TEST_SEEDS + k), epsilon, rng).0
            })
            .sum();
        total / n as f64
    }
}

/// Trains the RMIX role network (or, with `opts.kind = Goals`, the CIHRL goal network) as
/// `cfg` says; returns the summary. Writes into `opts.out`: `NAME.safetensors` + `NAME.toml`
/// (what `--rmix-checkpoint` / `policy.cihrl_checkpoint` load), the resume state beside it,
/// `metrics.csv`, `curve.png` and `train_state.json` (the summary, also what `--resume` reads).
pub fn train_q(cfg: &Config, opts: &QTrainOptions) -> anyhow::Result<TrainSummary> {
    let kind = opts.kind.unwrap_or(ActionKind::Roles);
    let tcfg = if kind == ActionKind::Roles { &cfg.rmix } else { &cfg.cihrl };
    if kind == ActionKind::Roles && cfg.policy.roles < 2 {
        bail!("policy.roles = {}: with one role there is no role to learn", cfg.policy.roles);
    }
    std::fs::create_dir_all(&opts.out).with_context(|| format!("cannot create {}", opts.out.display()))?;
    let env = cfg.env();
    let n = cfg.uav.count;
    let state_dim = SwarmEnv::new(env.clone(), cfg.seed).state_dim();
    let spec = run_spec(kind, &env, cfg.policy.roles, &tcfg.agent);
    let learner = QLearner::new(tcfg, spec, n, state_dim, cfg.seed).context("cannot build the networks")?;
    let mut buffer = ReplayBuffer::new(tcfg.buffer_size, state_dim, n, spec.dim());
    // Online, the network's roles override the proposals.
    let policy_cfg =
        PolicyConfig { kind: PolicyKind::Rally, roles_from: RoleSource::Rmix, ..cfg.policy.clone() };
    let mut own = cfg.clone();
    own.policy = match kind {
        ActionKind::Roles => PolicyConfig { roles_from: RoleSource::Rules, ..policy_cfg.clone() },
        ActionKind::Goals => PolicyConfig { kind: PolicyKind::Rules, ..cfg.policy.clone() },
    };
    // Episodes run on the calling thread: the setup's pool holds one idle thread.
    let setup = RunSetup::new(&own, 1, "train")?;
    let mut tr = Trainer { cfg, tcfg, kind, learner, setup, policy_cfg };
    let ckpt = checkpoint_path(&opts.out, kind);
    let state_path = opts.out.join("train_state.json");
    let start = Instant::now();
    let mut summary = if opts.resume {
        let text = std::fs::read_to_string(&state_path).with_context(|| {
            format!("cannot resume: no {} (was the run started with this --out?)", state_path.display())
        })?;
        let s: TrainSummary =
            serde_json::from_str(&text).with_context(|| format!("{} is damaged", state_path.display()))?;
        tr.learner.load(&ckpt).with_context(|| format!("cannot resume from {}", ckpt.display()))?;
        let tensors = load_tensors(&side_path(&ckpt, "buffer"))?;
        let map = tensors.into_iter().collect();
        buffer.from_tensors(&map).with_context(|| {
            format!("the replay buffer beside {} does not fit this config", ckpt.display())
        })?;
        s
    } else {
        let mut s = TrainSummary {
            trainer: section(kind).to_string(),
            mixer: tcfg.mixer.name().to_string(),
            ..TrainSummary::default()
        };
        for f in expand_logs(&opts.offline)? {
            for t in offline_transitions(&f, cfg, kind)? {
                buffer.push(&t);
                s.offline_transitions += 1;
            }
        }
        let offline = if kind == ActionKind::Roles { tcfg.offline_episodes } else { 0 };
        let mut offline_sum = 0.0;
        for e in 0..offline {
            let Some((reward, c)) = tr.offline_episode(cfg.seed.wrapping_add(OFFLINE_SEEDS + e)) else {
                break;
            };
            for x in &c.transitions {
                buffer.push(x);
            }
            s.offline_transitions += c.transitions.len() as u64;
            s.offline_episodes += 1;
            offline_sum += reward;
        }
        s.offline_return =
            if s.offline_episodes > 0 { offline_sum / s.offline_episodes as f64 } else { f64::NAN };
        s.random_return = tr.test(1.0);
        s.initial_return = tr.test(0.0);
        s.rows.push(QMetricsRow {
            phase: "offline".into(),
            epsilon: tcfg.epsilon(0),
            td_loss: f64::NAN,
            q_tot: f64::NAN,
            grad_norm: f64::NAN,
            train_return: s.offline_return,
            test_return: s.initial_return,
            ..QMetricsRow::default()
        });
        s
    };
    let wall0 = summary.wall_seconds;
    let last = summary.rows.last().cloned().unwrap_or_default();
    let (mut t, mut episode) = (last.t_env, last.episode);
    let mut stats: Vec<QStats> = Vec::new();
    let mut returns: Vec<f64> = Vec::new();
    let mut next_test = (t / tcfg.test_interval + 1) * tcfg.test_interval;
    if opts.verbose {
        eprintln!(
            "{}: random {:.0}, untrained {:.0}; {} offline transitions ({} LLM-role episodes, mean return {:.0}); t_env {t} of {}",
            section(kind),
            summary.random_return,
            summary.initial_return,
            summary.offline_transitions,
            summary.offline_episodes,
            summary.offline_return,
            tcfg.t_max
        );
    }
    while t < tcfg.t_max {
        let eps = tcfg.epsilon(t);
        let rng = substream(cfg.seed, Stream::Learn, 1_000_000 + episode);
        let (reward, c) = tr.episode(cfg.seed.wrapping_add(TRAIN_SEEDS + episode), eps, rng);
        for x in &c.transitions {
            buffer.push(x);
        }
        t += (c.transitions.len() + c.skipped) as u64;
        episode += 1;
        returns.push(reward);
        if buffer.len() >= tcfg.batch_size.min(buffer.capacity()) {
            for _ in 0..tcfg.updates_per_episode {
                let mut rng = substream(cfg.seed, Stream::Learn, 2_000_000_000 + tr.learner.updates());
                let batch = buffer.sample(tcfg.batch_size, &mut rng);
                stats.push(tr.learner.update(&batch).context("a training update failed")?);
            }
        }
        if t >= next_test || t >= tcfg.t_max {
            next_test = (t / tcfg.test_interval + 1) * tcfg.test_interval;
            let mean = |f: fn(&QStats) -> f64| {
                if stats.is_empty() {
                    f64::NAN
                } else {
                    stats.iter().map(f).sum::<f64>() / stats.len() as f64
                }
            };
            let row = QMetricsRow {
                phase: "online".into(),
                t_env: t,
                episode,
                updates: tr.learner.updates(),
                epsilon: tcfg.epsilon(t),
                td_loss: mean(|s| s.loss),
                q_tot: mean(|s| s.q_tot),
                grad_norm: mean(|s| s.grad_norm),
                train_return: returns.iter().sum::<f64>() / returns.len().max(1) as f64,
                test_return: tr.test(0.0),
            };
            if opts.verbose {
                eprintln!(
                    "t_env {:>7} | ep {:>5} | eps {:.3} | td {:.4} | q_tot {:8.3} | train {:9.0} | test {:9.0} | {:.0} s",
                    row.t_env,
                    row.episode,
                    row.epsilon,
                    row.td_loss,
                    row.q_tot,
                    row.train_return,
                    row.test_return,
                    start.elapsed().as_secs_f64()
                );
            }
            summary.final_return = row.test_return;
            summary.rows.push(row);
            stats.clear();
            returns.clear();
            summary.wall_seconds = wall0 + start.elapsed().as_secs_f64();
            save(cfg, &tr.learner, &buffer, &summary, &opts.out, kind)?;
        }
    }
    if summary.rows.len() == 1 {
        summary.final_return = summary.initial_return;
        save(cfg, &tr.learner, &buffer, &summary, &opts.out, kind)?;
    }
    Ok(summary)
}

/// Checkpoint, resume state, metrics CSV, curve PNG and summary, written as one set
/// ([`crate::fsio::write_set`]): a write that fails (a full disk) leaves the previous set whole.
fn save(
    cfg: &Config,
    learner: &QLearner,
    buffer: &ReplayBuffer,
    summary: &TrainSummary,
    out: &Path,
    kind: ActionKind,
) -> anyhow::Result<()> {
    crate::fsio::write_set(out, "train_state.json", |stage| {
        save_files(cfg, learner, buffer, summary, stage, kind)
    })
    .with_context(|| format!("cannot save the checkpoint in {}", out.display()))
}

/// What [`save`] writes, into `out`.
fn save_files(
    cfg: &Config,
    learner: &QLearner,
    buffer: &ReplayBuffer,
    summary: &TrainSummary,
    out: &Path,
    kind: ActionKind,
) -> anyhow::Result<()> {
    let ckpt = checkpoint_path(out, kind);
    learner.save(&ckpt, true).context("cannot write the checkpoint")?;
    save_tensors(&side_path(&ckpt, "buffer"), &buffer.to_tensors()?)
        .context("cannot write the replay buffer")?;
    // The run's config alone (what `--resume` compares flags with), then the checkpoint's
    // config: the same text plus the typed header the loaders read.
    let run = out.join(crate::runner::RunDir::CONFIG);
    write_atomic(&run, cfg.to_toml_string().as_bytes())
        .with_context(|| format!("cannot write {}", run.display()))?;
    let toml = crate::nn::checkpoint_config_path(&ckpt);
    let agent = if kind == ActionKind::Roles { &cfg.rmix.agent } else { &cfg.cihrl.agent };
    let header = QCheckpointHeader { spec: *learner.agent().spec(), agent: agent.clone() };
    let text = format!("{}\n{}", cfg.to_toml_string(), header.to_toml());
    write_atomic(&toml, text.as_bytes()).with_context(|| format!("cannot write {}", toml.display()))?;
    let json = serde_json::to_string_pretty(summary)? + "\n";
    write_atomic(&out.join("train_state.json"), json.as_bytes()).context("cannot write train_state.json")?;
    write_atomic(&out.join("metrics.csv"), metrics_csv(&summary.rows).as_bytes())
        .context("cannot write metrics.csv")?;
    plot_run(&out.join("curve.png"), std::slice::from_ref(summary))?;
    Ok(())
}

/// Trains one RMIX and one VDN network with the same config and seed into `out/rmix` and
/// `out/vdn`, then writes `out/curves.csv` (t_env, mixer, test return, TD loss, Q_tot) and
/// `out/curves.png`.
pub fn compare_mixers(cfg: &Config, opts: &QTrainOptions) -> anyhow::Result<Vec<TrainSummary>> {
    let mut runs = Vec::new();
    for mixer in [MixerKind::Rmix, MixerKind::Vdn] {
        let mut c = cfg.clone();
        match opts.kind {
            Some(ActionKind::Goals) => c.cihrl.mixer = mixer,
            _ => c.rmix.mixer = mixer,
        }
        let o = QTrainOptions { out: opts.out.join(mixer.name()), ..opts.clone() };
        runs.push(train_q(&c, &o)?);
    }
    let mut csv = String::from("t_env,mixer,test_return,td_loss,q_tot\n");
    for r in &runs {
        for m in &r.rows {
            csv.push_str(&format!("{},{},{},{},{}\n", m.t_env, r.mixer, m.test_return, m.td_loss, m.q_tot));
        }
    }
    write_atomic(&opts.out.join("curves.csv"), csv.as_bytes()).context("cannot write curves.csv")?;
    plot_run(&opts.out.join("curves.png"), &runs)?;
    Ok(runs)
}
