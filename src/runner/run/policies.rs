//! The policies of a run: [`policy_factory`] builds one [`PolicyFactory`] per run from the
//! resolved config (one LLM service, so the client's limits and the cache are shared by every
//! episode), and for the `replay` backend fills its [`ReplayBook`] from episode logs: every
//! `/decision` message's stage-1 and stage-2 replies, keyed by the episode seed, the decision
//! step and the agent, so a logged LLM run re-runs exactly without a server
//! (`--llm replay --set llm.replay=DIR`).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, bail};

use crate::config::Config;
use crate::llm::{BackendKind, LlmService, ReplayBook, Slot};
use crate::policy::PolicyFactory;
use crate::record::EpisodeLog;

/// The factory of `cfg`'s policies; fails on a bad cache path or unreadable replay logs.
pub fn policy_factory(cfg: &Config) -> anyhow::Result<PolicyFactory> {
    let env = cfg.env();
    if cfg.policy.kind.uses_llm() && cfg.llm.backend == BackendKind::Replay {
        let book = load_replay_book(Path::new(&cfg.llm.replay))?;
        let service = LlmService::with_replay(&cfg.llm, &cfg.policy.rules, book)?;
        return PolicyFactory::with_service(&cfg.policy, Arc::new(service), &env)
            .context("cannot set up the policy");
    }
    PolicyFactory::new(&cfg.policy, &cfg.llm, &env).context("cannot set up the policy")
}

/// The `.mcap` files `path` names: itself, or the ones directly inside it, sorted.
fn log_files(path: &Path) -> anyhow::Result<Vec<PathBuf>> {
    if path.is_file() {
        return Ok(vec![path.to_path_buf()]);
    }
    let entries = std::fs::read_dir(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    Ok(files)
}

/// Adds every decision of `log` to `book`. An empty reply was a call without an answer: it is
/// left out, so the replayed call fails as the logged one did.
pub fn add_log(book: &mut ReplayBook, log: &EpisodeLog) {
    let seed = log.start.seed;
    for d in &log.decisions {
        for (slot, text) in [(Slot::Initial, &d.initial_text), (Slot::Consensus, &d.consensus_text)] {
            if !text.is_empty() {
                book.insert(seed, d.step, d.agent, slot, text.clone());
            }
        }
    }
}

/// The replies recorded in the episode log(s) at `path` (a `.mcap` file or a directory of them).
pub fn load_replay_book(path: &Path) -> anyhow::Result<ReplayBook> {
    let files = log_files(path)?;
    if files.is_empty() {
        bail!("no episode logs (.mcap) in {}", path.display());
    }
    let mut book = ReplayBook::new();
    for f in &files {
        let log = EpisodeLog::read(f).with_context(|| format!("cannot replay {}", f.display()))?;
        add_log(&mut book, &log);
    }
    Ok(book)
}
