//! `rally eval`: resolve the config, run the episodes in parallel ([`crate::runner::evaluate`]),
//! write `results.json` and `config.toml` to the run directory, and print a table (or the JSON).
//! `--record` also writes one MCAP log per episode; `--live` streams the episodes to Foxglove.

use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Context;
use clap::{Args, ValueEnum};

use crate::config::resolve;
use crate::dynamics::DynamicsKind;
use crate::llm::LlmSummary;
use crate::record::{DEFAULT_LIVE_ADDR, LiveServer};
use crate::runner::{
    EvalOptions, EvalReport, MetricSummary, QUADROTOR_METRICS, RecordOptions, RunDir, RunIdentity, Shard,
    default_run_dir, evaluate_shard, run_metric_rows, to_json,
};

use super::{LayerArgs, LlmArgs};

/// What `rally eval` prints on stdout.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// A header line and an aligned table of mean, std and 95% CI per metric.
    #[default]
    Table,
    /// The results JSON (the same bytes as results.json).
    Json,
}

/// `rally eval`: run episodes in parallel and summarise every metric.
#[derive(Clone, Debug, Args)]
pub struct EvalArgs {
    /// The config layers.
    #[command(flatten)]
    pub layers: LayerArgs,
    /// The LLM backend flags (sugar for [llm] keys and policy.roles).
    #[command(flatten)]
    pub llm: LlmArgs,
    /// Run directory for results.json and config.toml [default: runs/eval-<UTC timestamp>].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Output on stdout.
    #[arg(long, value_enum, default_value_t = Format::Table)]
    pub format: Format,
    /// Write into --out even when it is not empty and not a run of this command (files of the
    /// same names are overwritten).
    #[arg(long)]
    pub force: bool,
    /// No progress bar and no timing line on stderr (the bar is hidden anyway when stderr is not a terminal).
    #[arg(long, short)]
    pub quiet: bool,
    /// Write one MCAP episode log per episode into DIR (zstd-chunked, for Foxglove and `rally
    /// replay`) [default DIR: <run dir>/episodes].
    #[arg(long, value_name = "DIR", num_args = 0..=1)]
    pub record: Option<Option<PathBuf>>,
    /// Stream each episode's /scene and /state to the Foxglove app through a WebSocket server
    /// on ADDR (HOST:PORT or PORT); episodes then run one after another [default ADDR: 127.0.0.1:8765].
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = DEFAULT_LIVE_ADDR, value_parser = parse_addr)]
    pub live: Option<LiveAddr>,
    /// Pace of the live view, in multiples of real time; 0 streams as fast as the episodes run.
    #[arg(long, value_name = "X", default_value_t = 1.0, value_parser = non_negative)]
    pub live_speed: f64,
    /// Run only shard K of N (0 <= K < N): the episodes k with k mod N = K, each with the seed it
    /// has in the whole run; `rally merge` combines the shards' run directories.
    #[arg(long, value_name = "K/N", value_parser = parse_shard)]
    pub shard: Option<Shard>,
}

fn parse_shard(s: &str) -> Result<Shard, String> {
    s.parse().map_err(|e: crate::runner::ShardError| e.to_string())
}

/// Where the live view listens.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LiveAddr {
    /// Host name or IP address.
    pub host: String,
    /// TCP port; 0 picks a free one.
    pub port: u16,
}

/// Parses `HOST:PORT`, `[IPv6]:PORT` or a bare `PORT` (on 127.0.0.1).
fn parse_addr(s: &str) -> Result<LiveAddr, String> {
    let bad = || format!("`{s}` is not HOST:PORT or PORT, e.g. {DEFAULT_LIVE_ADDR}");
    let s = s.trim();
    if let Ok(port) = s.parse::<u16>() {
        return Ok(LiveAddr { host: "127.0.0.1".into(), port });
    }
    if let Ok(addr) = s.parse::<std::net::SocketAddr>() {
        return Ok(LiveAddr { host: addr.ip().to_string(), port: addr.port() });
    }
    let (host, port) = s.rsplit_once(':').ok_or_else(bad)?;
    let port = port.parse::<u16>().map_err(|_| bad())?;
    if host.is_empty() || host.contains(':') {
        return Err(bad());
    }
    Ok(LiveAddr { host: host.to_string(), port })
}

fn non_negative(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("`{s}` is not a number >= 0")),
    }
}

/// Runs `rally eval`.
pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    let mut layers = args.layers.layers();
    layers.sugar.extend(args.llm.sugar());
    let cfg = resolve(&layers)?;
    let shard = args.shard.unwrap_or_default();
    if shard.indices(cfg.eval.episodes).next().is_none() {
        anyhow::bail!("--shard {shard} owns no episode: eval.episodes is {}", cfg.eval.episodes);
    }
    let out = args.out.clone().unwrap_or_else(|| default_run_dir(Path::new("runs"), "eval"));
    let dir = RunDir::claim(out, "eval", args.force)?;
    // An earlier run's results are replaced only by the same run, or with --force.
    let seeds = shard.indices(cfg.eval.episodes).map(|k| cfg.seed.wrapping_add(k as u64)).collect();
    let identity = RunIdentity { config_hash: cfg.results_hash(), seeds };
    if identity.may_write_into(dir.path(), args.force)? && !args.quiet {
        let _ = writeln!(
            io::stderr(),
            "eval: {} holds this same run (config hash {}); it runs again and rewrites it",
            dir.path().display(),
            identity.config_hash
        );
    }
    // The config goes first, so even an interrupted run leaves what it was running.
    dir.write_config(&cfg)?;
    let record = args.record.clone().map(|d| d.unwrap_or_else(|| dir.path().join("episodes")));
    let live = match &args.live {
        Some(a) => {
            let server = LiveServer::start(&a.host, a.port)?;
            // Printed even with --quiet: without it there is nothing to connect to.
            let _ = writeln!(
                io::stderr(),
                "live: streaming /scene and /state on {} (in Foxglove: Open connection > Foxglove WebSocket)",
                server.url()
            );
            Some(Arc::new(server))
        }
        None => None,
    };
    let rec = RecordOptions {
        dir: record.clone(),
        config: cfg.record.clone(),
        live: live.clone(),
        live_speed: args.live_speed,
    };
    let report = evaluate_shard(&cfg, &EvalOptions { quiet: args.quiet }, &rec, shard);
    drop(rec);
    if let Some(server) = live.and_then(|l| Arc::try_unwrap(l).ok()) {
        server.stop();
    }
    let report = report?;
    let json = to_json(&report)?;
    dir.write(RunDir::RESULTS, json.as_bytes())?;
    // LLM figures with the run-dependent ones (cache hits, latencies), apart from results.json.
    let llm = cfg.policy.kind.uses_llm().then(|| LlmSummary::of(report.episodes.iter().map(|e| &e.llm)));
    if let Some(s) = &llm {
        dir.write("llm.json", to_json(s)?.as_bytes())?;
    }
    if let (Some(logs), false) = (&record, args.quiet) {
        let _ = writeln!(io::stderr(), "eval: {} episode logs in {}", report.logs.len(), logs.display());
    }
    if !args.quiet {
        let rate = report.episode_count as f64 / report.wall_seconds.max(1e-9);
        let _ = writeln!(
            io::stderr(),
            "eval: {} episodes{} in {:.2} s on {} threads ({rate:.2} episodes/s)",
            report.episode_count,
            if shard.is_all() { String::new() } else { format!(" (shard {shard})") },
            report.wall_seconds,
            report.threads,
        );
    }
    let text = match args.format {
        Format::Json => json,
        Format::Table => {
            render_table(&report, dir.path(), cfg.dynamics.kind)
                + &llm.map(|s| s.render()).unwrap_or_default()
        }
    };
    let mut out = io::stdout().lock();
    out.write_all(text.as_bytes()).and_then(|()| out.flush()).context("cannot write to stdout")?;
    Ok(())
}

/// The header line and the aligned table `--format table` prints: every metric that applies
/// to the run (no `llm_*` rows for a policy that asks no LLM, no quadrotor rows for the point
/// mass: `dynamics`), then the run-dependent rows of an LLM run.
pub fn render_table(report: &EvalReport, dir: &Path, dynamics: DynamicsKind) -> String {
    let mut s = format!(
        "policy {} | agents {} | episodes {} | steps {} | seed {} | config {} | run {}\n",
        report.policy,
        report.agents,
        report.episode_count,
        report.steps,
        report.seed,
        report.config_hash,
        dir.display(),
    );
    let header = ["metric", "mean", "std", "ci95 low", "ci95 high", "min", "max"];
    // The llm_* rows are all zero for a policy that asks no LLM (results.json keeps them). An
    // LLM run also gets the run-dependent rows (AIT, the local model's memory), which
    // results.json leaves out (llm.json has them).
    let asks_llm = report.summary.iter().any(|m| m.metric == "llm_calls" && m.max > 0.0);
    let run_rows = if asks_llm { run_metric_rows(&report.episodes) } else { Vec::new() };
    let rows: Vec<[String; 7]> = report
        .summary
        .iter()
        .filter(|m| asks_llm || !m.metric.starts_with("llm_"))
        .filter(|m| dynamics == DynamicsKind::Px4 || !QUADROTOR_METRICS.contains(&m.metric.as_str()))
        .chain(&run_rows)
        .map(row)
        .collect();
    let mut widths = header.map(str::len);
    for r in &rows {
        for (w, cell) in widths.iter_mut().zip(r) {
            *w = (*w).max(cell.len());
        }
    }
    let mut line = |cells: [&str; 7]| {
        for (i, (cell, w)) in cells.iter().zip(widths).enumerate() {
            if i == 0 {
                s.push_str(&format!("{cell:<w$}"));
            } else {
                s.push_str(&format!("  {cell:>w$}"));
            }
        }
        s.push('\n');
    };
    line(header);
    for r in &rows {
        line([&r[0], &r[1], &r[2], &r[3], &r[4], &r[5], &r[6]]);
    }
    s
}

/// One table row: the metric name and its numbers, "n/a" where undefined (one episode).
fn row(m: &MetricSummary) -> [String; 7] {
    let opt = |v: Option<f64>| v.filter(|v| v.is_finite()).map_or_else(|| "n/a".to_string(), num);
    [m.metric.clone(), num(m.mean), opt(m.std), opt(m.ci95_low), opt(m.ci95_high), num(m.min), num(m.max)]
}

/// A number with 3 decimals (4 significant digits for small magnitudes).
fn num(v: f64) -> String {
    if v != 0.0 && v.abs() < 0.01 { format!("{v:.3e}") } else { format!("{v:.3}") }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runner::{EpisodeResult, summarize};

    fn report(n: usize) -> EvalReport {
        let episodes: Vec<EpisodeResult> = (0..n as u64)
            .map(|seed| EpisodeResult {
                seed,
                reward: -100.0 * (seed as f64 + 1.0),
                ..EpisodeResult::default()
            })
            .collect();
        EvalReport {
            policy: "rules".into(),
            agents: 8,
            episode_count: n,
            seed: 0,
            steps: 1000,
            config_hash: "abc".into(),
            wall_seconds: 1.0,
            threads: 2,
            logs: Vec::new(),
            summary: summarize(&episodes),
            episodes,
        }
    }

    #[test]
    fn table_columns_line_up() {
        let t = render_table(&report(3), Path::new("runs/x"), DynamicsKind::PointMass);
        let lines: Vec<&str> = t.lines().collect();
        assert!(lines[0].contains("policy rules") && lines[0].contains("run runs/x"), "{}", lines[0]);
        let width = lines[1].len();
        assert!(lines[1..].iter().all(|l| l.len() == width), "{t}");
        assert!(lines.iter().any(|l| l.starts_with("reward ") && l.contains("-200.000")), "{t}");
    }

    #[test]
    fn an_llm_run_prints_its_ait_rows_and_a_non_llm_run_none() {
        let mut r = report(2);
        assert!(!render_table(&r, Path::new("r"), DynamicsKind::PointMass).contains("llm_"));
        for e in &mut r.episodes {
            e.llm.calls = 4;
            e.llm.rounds_ms = vec![250.0, 750.0];
        }
        r.summary = summarize(&r.episodes);
        let t = render_table(&r, Path::new("r"), DynamicsKind::PointMass);
        let round = t.lines().find(|l| l.starts_with("llm_ait_round_s ")).unwrap_or_else(|| panic!("{t}"));
        assert!(round.contains(" 0.500 "), "{round}");
        // No inference call (rules answers) and no local model: no call AIT, no memory rows.
        assert!(!t.contains("llm_ait_call_s") && !t.contains("llm_model_mb"), "{t}");
        let width = t.lines().nth(1).unwrap().len();
        assert!(t.lines().skip(1).all(|l| l.len() == width), "{t}");
    }

    #[test]
    fn the_quadrotor_rows_are_left_out_for_the_point_mass_only() {
        let r = report(2);
        let point = render_table(&r, Path::new("r"), DynamicsKind::PointMass);
        let px4 = render_table(&r, Path::new("r"), DynamicsKind::Px4);
        for m in QUADROTOR_METRICS {
            assert!(!point.contains(m) && px4.contains(&format!("{m} ")), "{m}\n{point}\n{px4}");
        }
        assert_eq!(px4.lines().count(), point.lines().count() + QUADROTOR_METRICS.len());
    }

    #[test]
    fn one_episode_prints_na_for_the_spread() {
        let t = render_table(&report(1), Path::new("r"), DynamicsKind::PointMass);
        let reward = t.lines().find(|l| l.starts_with("reward")).unwrap();
        assert_eq!(reward.matches("n/a").count(), 3, "{reward}");
    }
}
