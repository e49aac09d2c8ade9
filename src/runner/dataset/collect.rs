//! Teacher-data collection (`rally collect-gpt`, the data half of the paper's Algorithm 2): runs
//! episodes of the configured LLM policy (the two-stage `rally` consensus with a teacher model)
//! and records each one, every call with its prompts, reply, parse result, role and tokens, in
//! its MCAP log; the reward that followed each call is in the same log's `/state`.
//!
//! A collection directory holds `config.toml` (written by the CLI), `episodes/` (one log per
//! episode, `episode-0003-seed-3.mcap`) and `collect.json` (what the last session did).
//! Episodes are identified by their seed: a finished episode is a renamed log that reads to its
//! `/episode` end message. Resuming skips those and re-runs the rest from the start, so an
//! interrupted run loses at most the episodes in progress, and no seed is ever logged twice
//! (episode k always writes the same file name). With the response cache on, the re-run of an
//! interrupted episode gets the answers it already paid for from the cache.
//!
//! [`CollectOptions::stop`] (set by Ctrl-C / SIGTERM in the CLI) ends the run gracefully: every
//! decision round in flight completes its calls, no new episode starts, the logs in progress
//! are closed as readable `.partial` files, and finished ones are renamed.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use rayon::prelude::*;
use serde::Serialize;

use crate::config::Config;
use crate::decision::Source;
use crate::env::{StepOutcome, SwarmEnv};
use crate::llm::CallTrace;
use crate::policy::Decision;
use crate::record::{EpisodeLog, Finisher, McapSink, Recorder};

use crate::runner::run::episode::{EpisodeObserver, EpisodeResult};
use crate::runner::run::recording::{RecordingObserver, episode_log_path, episode_meta};
use crate::runner::run::run_dir::{to_json, write_atomic};
use crate::runner::run::setup::RunSetup;

/// The episode-log folder of a collection directory.
pub const EPISODES_DIR: &str = "episodes";
/// The session summary of a collection directory.
pub const COLLECT_JSON: &str = "collect.json";

/// How to run a collection.
#[derive(Clone, Debug)]
pub struct CollectOptions {
    /// The collection directory.
    pub dir: PathBuf,
    /// Continue a collection: skip the seeds already finished. Without it, a directory that
    /// already holds episode logs is an error.
    pub resume: bool,
    /// Time between progress lines on stderr; `None` prints none.
    pub progress_every: Option<Duration>,
    /// Set to stop gracefully (see the module docs).
    pub stop: Arc<AtomicBool>,
}

/// Call counts of a session.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct CallCounts {
    /// Calls made (every answer, from the network or the cache).
    pub calls: u64,
    /// Calls that went to the network.
    pub network_calls: u64,
    /// Calls without an answer.
    pub failed_calls: u64,
    /// Prompt tokens of the network calls.
    pub prompt_tokens: u64,
    /// Completion tokens of the network calls.
    pub completion_tokens: u64,
    /// What the network calls cost at `[collect]`'s prices, in USD.
    pub spend_usd: f64,
}

/// What a collection session did (`collect.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct CollectReport {
    /// Episodes the collection wants (`eval.episodes`), seeds `seed .. seed + episodes`.
    pub episodes: usize,
    /// The base seed.
    pub seed: u64,
    /// Seeds finished before this session.
    pub already_finished: Vec<u64>,
    /// Seeds finished in this session.
    pub finished: Vec<u64>,
    /// Seeds still to run.
    pub missing: Vec<u64>,
    /// Whether the session was stopped before it ran everything.
    pub interrupted: bool,
    /// Set when the session stopped because `collect.max_consecutive_failures` calls in a row got
    /// no answer: the last one's error.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gave_up: Option<String>,
    /// This session's calls.
    pub calls: CallCounts,
    /// This session's wall time, in s.
    pub wall_seconds: f64,
}

/// The finished episode logs in `logs` (a collection's `episodes/`), by seed. Unreadable,
/// foreign and unfinished files are not finished episodes; `.partial` files are ignored.
pub fn finished_logs(logs: &Path) -> anyhow::Result<BTreeMap<u64, PathBuf>> {
    let mut out = BTreeMap::new();
    if !logs.exists() {
        return Ok(out);
    }
    let entries = std::fs::read_dir(logs).with_context(|| format!("cannot read {}", logs.display()))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    for f in files {
        if let Ok(log) = EpisodeLog::read(&f)
            && log.is_complete()
        {
            out.insert(log.start.seed, f);
        }
    }
    Ok(out)
}

/// Live counters shared by the episodes of a session.
#[derive(Debug, Default)]
struct Progress {
    done: AtomicUsize,
    running: AtomicUsize,
    calls: AtomicU64,
    network: AtomicU64,
    failed: AtomicU64,
    prompt: AtomicU64,
    completion: AtomicU64,
    /// Calls in a row without an answer (reset by any answer).
    streak: AtomicU64,
    /// The error of the call that reached `collect.max_consecutive_failures`.
    gave_up: std::sync::Mutex<Option<String>>,
}

impl Progress {
    fn counts(&self, cfg: &Config) -> CallCounts {
        let (prompt, completion) =
            (self.prompt.load(Ordering::Relaxed), self.completion.load(Ordering::Relaxed));
        CallCounts {
            calls: self.calls.load(Ordering::Relaxed),
            network_calls: self.network.load(Ordering::Relaxed),
            failed_calls: self.failed.load(Ordering::Relaxed),
            prompt_tokens: prompt,
            completion_tokens: completion,
            spend_usd: cfg.collect.spend(prompt, completion),
        }
    }

    /// "collect-gpt: 2/10 episodes (+1 running) | 320 calls, 41.2k tokens, $0.21 | per minute: ...".
    fn line(&self, cfg: &Config, total: usize, already: usize, elapsed: Duration) -> String {
        let c = self.counts(cfg);
        let done = self.done.load(Ordering::Relaxed);
        let tokens = c.prompt_tokens + c.completion_tokens;
        let minutes = (elapsed.as_secs_f64() / 60.0).max(1e-9);
        format!(
            "collect-gpt: {}/{total} episodes (+{} running) | {} calls ({} failed), {} tokens, ${:.2} | per minute: {:.1} episodes, {:.0} calls, {} tokens, ${:.2}",
            already + done,
            self.running.load(Ordering::Relaxed),
            c.calls,
            c.failed_calls,
            kilo(tokens as f64),
            c.spend_usd,
            done as f64 / minutes,
            c.calls as f64 / minutes,
            kilo(tokens as f64 / minutes),
            c.spend_usd / minutes,
        )
    }
}

/// 41234 -> "41.2k".
fn kilo(x: f64) -> String {
    if x >= 1e6 {
        format!("{:.2}M", x / 1e6)
    } else if x >= 1e3 {
        format!("{:.1}k", x / 1e3)
    } else {
        format!("{x:.0}")
    }
}

/// Records one episode, counts its calls and stops it when asked.
struct CollectObserver<'a> {
    inner: RecordingObserver,
    progress: &'a Progress,
    stop: &'a AtomicBool,
    /// `collect.max_consecutive_failures` (0 = never give up).
    max_failures: u64,
    finished: bool,
}

impl EpisodeObserver for CollectObserver<'_> {
    fn on_start(&mut self, env: &SwarmEnv) {
        self.inner.on_start(env);
    }

    fn on_decision(&mut self, env: &SwarmEnv, decisions: &[Decision]) {
        self.inner.on_decision(env, decisions);
    }

    fn on_llm_calls(&mut self, env: &SwarmEnv, calls: &[CallTrace]) {
        let p = self.progress;
        for c in calls {
            p.calls.fetch_add(1, Ordering::Relaxed);
            if c.reply.is_none() {
                p.failed.fetch_add(1, Ordering::Relaxed);
                let streak = p.streak.fetch_add(1, Ordering::SeqCst) + 1;
                if self.max_failures > 0 && streak >= self.max_failures {
                    let mut gave_up = p.gave_up.lock().unwrap_or_else(|e| e.into_inner());
                    if gave_up.is_none() {
                        *gave_up = Some(c.error.clone().unwrap_or_else(|| "no answer".to_string()));
                    }
                    // Ends the session as Ctrl-C would: rounds in flight finish, logs close.
                    self.stop.store(true, Ordering::SeqCst);
                }
            } else {
                p.streak.store(0, Ordering::SeqCst);
            }
            if c.source == Source::Network {
                p.network.fetch_add(1, Ordering::Relaxed);
                p.prompt.fetch_add(u64::from(c.prompt_tokens), Ordering::Relaxed);
                p.completion.fetch_add(u64::from(c.completion_tokens), Ordering::Relaxed);
            }
        }
        self.inner.on_llm_calls(env, calls);
    }

    fn on_step(&mut self, env: &SwarmEnv, outcome: &StepOutcome) {
        self.inner.on_step(env, outcome);
    }

    fn on_finish(&mut self, env: &SwarmEnv, result: &EpisodeResult) {
        self.finished = true;
        self.inner.on_finish(env, result);
    }

    fn keep_going(&mut self) -> bool {
        !self.stop.load(Ordering::SeqCst)
    }
}

/// Runs the collection `cfg` describes into `opts.dir` (see the module docs) and writes
/// `collect.json`. An interrupted session is not an error: [`CollectReport::interrupted`] says so.
pub fn collect(cfg: &Config, opts: &CollectOptions) -> anyhow::Result<CollectReport> {
    let logs = opts.dir.join(EPISODES_DIR);
    std::fs::create_dir_all(&logs).with_context(|| format!("cannot create {}", logs.display()))?;
    let done = finished_logs(&logs)?;
    if !opts.resume {
        let any = std::fs::read_dir(&logs)
            .with_context(|| format!("cannot read {}", logs.display()))?
            .filter_map(|e| e.ok())
            .any(|e| e.file_name().to_string_lossy().contains(".mcap"));
        if any {
            bail!(
                "{} already holds episode logs; pass --resume to continue that collection",
                opts.dir.display()
            );
        }
    }
    let n = cfg.eval.episodes;
    let seed_of = |k: usize| cfg.seed.wrapping_add(k as u64);
    let already: Vec<u64> = (0..n).map(seed_of).filter(|s| done.contains_key(s)).collect();
    let todo: Vec<usize> = (0..n).filter(|&k| !done.contains_key(&seed_of(k))).collect();
    // One setup: every episode shares the client's concurrency and rate limits and the cache,
    // and the pursuer's checkpoint is read (and checked) before the first episode.
    let setup = RunSetup::new(cfg, cfg.eval.jobs, "collect")?;
    let finisher = Finisher::start()?;
    let progress = Progress::default();
    let stop = opts.stop.as_ref();
    let start = Instant::now();
    let one = |k: usize| -> anyhow::Result<Option<u64>> {
        if stop.load(Ordering::SeqCst) {
            return Ok(None);
        }
        let seed = seed_of(k);
        let sink = McapSink::create(&episode_log_path(&logs, k, seed), &cfg.record)?;
        let recorder = Recorder::new(cfg.record.clone(), Some(sink), None);
        let inner = RecordingObserver::new(recorder, episode_meta(cfg, seed));
        let max_failures = cfg.collect.max_consecutive_failures as u64;
        let mut observer =
            CollectObserver { inner, progress: &progress, stop, max_failures, finished: false };
        progress.running.fetch_add(1, Ordering::Relaxed);
        setup.run(seed, &mut observer);
        progress.running.fetch_sub(1, Ordering::Relaxed);
        if !observer.finished {
            // Dropping the recorder closes the `.partial` log as a readable, unfinished file.
            return Ok(None);
        }
        observer.inner.finish(Some(&finisher))?;
        progress.done.fetch_add(1, Ordering::Relaxed);
        Ok(Some(seed))
    };
    let finished_flag = AtomicBool::new(false);
    let already_n = already.len();
    let ran: Vec<anyhow::Result<Option<u64>>> = std::thread::scope(|s| {
        if let Some(every) = opts.progress_every {
            let (progress, finished_flag) = (&progress, &finished_flag);
            s.spawn(move || report_progress(cfg, progress, stop, finished_flag, every, n, already_n, start));
        }
        let ran = setup.pool().install(|| todo.par_iter().map(|&k| one(k)).collect());
        finished_flag.store(true, Ordering::SeqCst);
        ran
    });
    // Every finished log is renamed before the report says it exists.
    finisher.wait()?;
    let mut finished = Vec::new();
    for r in ran {
        if let Some(seed) = r? {
            finished.push(seed);
        }
    }
    finished.sort_unstable();
    let missing: Vec<u64> =
        todo.iter().map(|&k| seed_of(k)).filter(|s| finished.binary_search(s).is_err()).collect();
    let gave_up = progress.gave_up.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let report = CollectReport {
        episodes: n,
        seed: cfg.seed,
        already_finished: already,
        interrupted: !missing.is_empty(),
        gave_up,
        finished,
        missing,
        calls: progress.counts(cfg),
        wall_seconds: start.elapsed().as_secs_f64(),
    };
    let file = opts.dir.join(COLLECT_JSON);
    write_atomic(&file, to_json(&report)?.as_bytes())
        .with_context(|| format!("cannot write {}", file.display()))?;
    Ok(report)
}

/// Prints a progress line every `every` until `finished`, one when a stop is first seen, and a
/// last one at the end.
#[allow(clippy::too_many_arguments)]
fn report_progress(
    cfg: &Config,
    progress: &Progress,
    stop: &AtomicBool,
    finished: &AtomicBool,
    every: Duration,
    total: usize,
    already: usize,
    start: Instant,
) {
    let mut last = Instant::now();
    let mut told_stop = false;
    let say = |s: &str| {
        let _ = writeln!(std::io::stderr(), "{s}");
    };
    while !finished.load(Ordering::SeqCst) {
        std::thread::sleep(Duration::from_millis(50));
        if stop.load(Ordering::SeqCst) && !told_stop {
            told_stop = true;
            let gave_up = progress.gave_up.lock().map(|g| g.is_some()).unwrap_or(false);
            say(if gave_up {
                "collect-gpt: stopping after too many failed calls in a row: finishing the calls in flight and closing the logs"
            } else {
                "collect-gpt: stopping: finishing the calls in flight and closing the logs (again to quit at once)"
            });
        }
        if last.elapsed() >= every {
            last = Instant::now();
            say(&progress.line(cfg, total, already, start.elapsed()));
        }
    }
    say(&progress.line(cfg, total, already, start.elapsed()));
}
