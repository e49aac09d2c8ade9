//! `rally sitl`: one episode flown through MAVLink offboard control ([`crate::runner::run_sitl`]),
//! recorded as an MCAP log with `/sitl/link`, its report in `results.json`.

use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, bail};
use clap::Args;
use signal_hook::consts::{SIGINT, SIGTERM};

use crate::config::{Sugar, resolve};
use crate::record::{McapSink, Recorder};
use crate::runner::{
    RecordingObserver, RunDir, RunSetup, default_run_dir, episode_log_path, episode_meta, run_sitl, to_json,
};
use crate::sitl::config::endpoint_host_port;

use super::{LayerArgs, LlmArgs};

/// `rally sitl`: fly one episode with the bodies out there.
#[derive(Clone, Debug, Args)]
pub struct SitlArgs {
    /// The config layers.
    #[command(flatten)]
    pub layers: LayerArgs,
    /// The LLM backend flags (sugar for [llm] keys and policy.roles).
    #[command(flatten)]
    pub llm: LlmArgs,
    /// MAVLink endpoints (`udpin:HOST:PORT`): one is vehicle 0's, vehicle i then on PORT + i
    /// (sitl.host, sitl.base_port); several are one per vehicle in UAV order (sitl.endpoints)
    /// [config default: udpin:127.0.0.1:14540].
    #[arg(long, value_name = "ENDPOINT", num_args = 1..)]
    pub mavlink: Vec<String>,
    /// Run directory for results.json, config.toml and the episode log [default: runs/sitl-<UTC time>].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Write into --out even when it holds an earlier run (its files are replaced).
    #[arg(long)]
    pub force: bool,
    /// Only errors on stderr.
    #[arg(long, short)]
    pub quiet: bool,
}

/// The `--mavlink` flags as config sugar.
fn mavlink_sugar(endpoints: &[String]) -> anyhow::Result<Vec<Sugar>> {
    let flag = "--mavlink".to_string();
    let mut parsed = Vec::with_capacity(endpoints.len());
    for e in endpoints {
        match endpoint_host_port(e) {
            Some(hp) => parsed.push(hp),
            None => bail!("--mavlink {e}: not udpin:HOST:PORT (or udpout:HOST:PORT)"),
        }
    }
    Ok(match (endpoints, parsed.as_slice()) {
        ([], _) => Vec::new(),
        ([one], &[(host, port)]) if one.starts_with("udpin:") => vec![
            Sugar { flag: flag.clone(), key: "sitl.host".into(), value: toml::Value::String(host.into()) },
            Sugar { flag, key: "sitl.base_port".into(), value: toml::Value::Integer(port.into()) },
        ],
        (many, _) => {
            let list = many.iter().map(|e| toml::Value::String(e.clone())).collect();
            vec![Sugar { flag, key: "sitl.endpoints".into(), value: toml::Value::Array(list) }]
        }
    })
}

/// Runs `rally sitl`.
pub fn run(args: SitlArgs) -> anyhow::Result<()> {
    if args.layers.episodes.is_some_and(|e| e != 1) || args.layers.jobs.is_some() {
        bail!("--episodes and --jobs do not apply to `rally sitl`: it flies one episode in real time");
    }
    let mut layers = args.layers.layers();
    layers.sugar.extend(args.llm.sugar());
    layers.sugar.extend(mavlink_sugar(&args.mavlink)?);
    let cfg = resolve(&layers)?;
    let n = cfg.uav.count;
    if cfg.sitl.endpoints.is_empty() {
        let last = cfg.sitl.base_port as usize + n - 1;
        if last > 65535 {
            bail!(
                "sitl.base_port = {} puts vehicle {} on port {last}, past 65535",
                cfg.sitl.base_port,
                n - 1
            );
        }
    } else if cfg.sitl.endpoints.len() != n {
        bail!("sitl.endpoints lists {} endpoints for uav.count = {n} vehicles", cfg.sitl.endpoints.len());
    }
    // PX4 drops out of OFFBOARD when setpoints come slower than 2 Hz.
    if cfg.episode.dt >= 0.5 {
        bail!(
            "episode.dt = {} s is too slow for `rally sitl`: PX4 needs setpoints above 2 Hz (dt < 0.5 s)",
            cfg.episode.dt
        );
    }
    let out = args.out.clone().unwrap_or_else(|| default_run_dir(Path::new("runs"), "sitl"));
    let dir = RunDir::claim(out, "sitl", args.force)?;
    if !args.force && dir.path().join(RunDir::RESULTS).exists() {
        bail!(
            "{} holds an earlier `rally sitl` flight (a flight is never the same run twice); choose another --out, or pass --force to replace it",
            dir.path().display()
        );
    }
    dir.write_config(&cfg)?;
    let setup = RunSetup::new(&cfg, 1, "sitl")?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [SIGINT, SIGTERM] {
        // A second signal (the flag already set) exits at once, without landing.
        signal_hook::flag::register_conditional_shutdown(sig, 130, Arc::clone(&stop))
            .and_then(|_| signal_hook::flag::register(sig, Arc::clone(&stop)))
            .context("cannot install the Ctrl-C / SIGTERM handler")?;
    }
    let logs = dir.path().join("episodes");
    std::fs::create_dir_all(&logs).with_context(|| format!("cannot create {}", logs.display()))?;
    let seed = cfg.seed;
    let log = episode_log_path(&logs, 0, seed);
    let file =
        McapSink::create(&log, &cfg.record).with_context(|| format!("cannot create {}", log.display()))?;
    let mut recorder =
        RecordingObserver::new(Recorder::new(cfg.record.clone(), Some(file), None), episode_meta(&cfg, seed));
    let quiet = args.quiet;
    let mut say = |line: &str| {
        if !quiet {
            let _ = writeln!(io::stderr(), "sitl: {line}");
        }
    };
    let report = run_sitl(&cfg, &setup, seed, Some(&mut recorder), &stop, &mut say);
    // The log is finished whatever happened, so a failed flight can still be replayed; one of a
    // handshake that failed holds nothing and is removed.
    let written = recorder.finish(None);
    let report = match report {
        Ok(r) => r,
        Err(e) => {
            if let Ok(Some(p)) = &written
                && e.chain().any(|c| c.to_string() == "sitl handshake")
            {
                let _ = std::fs::remove_file(p);
            }
            return Err(e);
        }
    };
    let written = written?;
    dir.write(RunDir::RESULTS, to_json(&report)?.as_bytes())?;
    if !quiet {
        let r = &report;
        let _ = writeln!(
            io::stderr(),
            "sitl: {} steps{}, return {:.1}, {} targets completed, {} of {n} vehicles lost; log {}",
            r.steps,
            if r.finished { String::new() } else { format!(" ({})", r.stopped) },
            r.result.reward,
            r.result.info.targets_completed,
            r.lost.len(),
            written.map_or_else(|| "none".into(), |p| p.display().to_string())
        );
    }
    if report.finished || report.stopped.starts_with("stopped") {
        Ok(())
    } else {
        bail!(
            "sitl: {} after {} steps; see {}",
            report.stopped,
            report.steps,
            dir.path().join(RunDir::RESULTS).display()
        )
    }
}
