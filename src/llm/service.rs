//! [`LlmService`]: answers the calls of one stage for every agent at once, from the configured
//! [`Backend`]: `rules` (the built-in reasoner writes the sentences), `openai` (rendered prompts,
//! the response cache, then concurrent HTTP calls), `replay` (recorded answers) or `local` (the
//! in-process GGUF model). One service is shared by every episode of a run, so the client's
//! concurrency and rate limits hold for the whole run.

use super::answer::Answer;
use super::ask::Round;
use super::backend::{Backend, Shared};
use super::config::{BackendKind, LlmConfig};
use super::error::LlmError;
use super::parse::{Reading, read_answer};
use super::prompt::PromptSet;
use super::replay::ReplayBook;
use super::servers::Servers;
use super::stats::LlmStats;
use crate::reason::Ask;
use crate::reason::{RulesConfig, RulesReasoner};

/// The LLM backend of a run.
pub struct LlmService {
    shared: Shared,
    rules: RulesReasoner,
    backend: Box<dyn Backend>,
}

impl std::fmt::Debug for LlmService {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LlmService")
            .field("backend", &self.shared.cfg.backend)
            .field("model", &self.shared.cfg.model)
            .finish()
    }
}

impl LlmService {
    /// The service `cfg` describes; `rules` are the reasoner's weights (for the `rules` backend
    /// and the rules CoNavGPT planner). Backend `replay` needs [`LlmService::with_replay`].
    pub fn new(cfg: &LlmConfig, rules: &RulesConfig) -> Result<Self, LlmError> {
        if cfg.backend == BackendKind::Replay {
            return Err(LlmError::Replay(
                "the replay backend needs recorded decisions (a ReplayBook)".into(),
            ));
        }
        Self::build(cfg, rules, None, None)
    }

    /// A `local` service whose engine loads `file` in place of `cfg.model` (the model with its
    /// LoRA adapter merged, written by the caller); `cfg.model` stays the name its records carry.
    pub fn with_model_file(
        cfg: &LlmConfig,
        rules: &RulesConfig,
        file: &std::path::Path,
    ) -> Result<Self, LlmError> {
        Self::build(cfg, rules, None, Some(file))
    }

    /// A `replay` service answering from `book` (whatever `cfg.backend` says).
    pub fn with_replay(cfg: &LlmConfig, rules: &RulesConfig, book: ReplayBook) -> Result<Self, LlmError> {
        Self::build(cfg, rules, Some(book), None)
    }

    fn build(
        cfg: &LlmConfig,
        rules: &RulesConfig,
        book: Option<ReplayBook>,
        model_file: Option<&std::path::Path>,
    ) -> Result<Self, LlmError> {
        let mut prompts = PromptSet::new(&cfg.prompt_dir)?;
        prompts.set_few_shot(cfg.few_shot);
        let reasoner = RulesReasoner::new(rules.clone());
        let mut cfg = cfg.clone();
        let backend: Box<dyn Backend> = match (book, cfg.backend) {
            (Some(book), _) => {
                cfg.backend = BackendKind::Replay;
                Box::new(book)
            }
            (None, BackendKind::Openai) => Box::new(Servers::new(&cfg)?),
            (None, BackendKind::Local) => {
                local_backend(&cfg, model_file.unwrap_or(std::path::Path::new(&cfg.model)))?
            }
            (None, _) => Box::new(reasoner.clone()),
        };
        Ok(Self { shared: Shared { cfg, prompts }, rules: reasoner, backend })
    }

    /// The backend in use.
    pub fn backend(&self) -> BackendKind {
        self.shared.cfg.backend
    }

    /// The configuration.
    pub fn config(&self) -> &LlmConfig {
        &self.shared.cfg
    }

    /// The prompt templates.
    pub fn prompts(&self) -> &PromptSet {
        &self.shared.prompts
    }

    /// Answers every ask of one stage (concurrently for `openai`), in ask order, and counts the
    /// run-dependent figures (cache hits, requests, retries, latencies, errors, who answered and
    /// the inference times behind the AIT, the model's footprint) into `stats`. Each answer's
    /// `reading` is the goal its text names for the call's stage, read here once.
    pub fn answer_all(&self, round: &Round<'_>, asks: &[Ask], stats: &mut LlmStats) -> Vec<Answer> {
        let mut answers = self.backend.answer(&self.shared, round, asks, stats);
        let (grid, tol) = (round.ctx.goal_points, self.shared.cfg.goal_tolerance);
        for (ask, a) in asks.iter().zip(&mut answers) {
            a.reading = a.text.as_deref().map_or(Reading::NoAnswer, |t| read_answer(ask.stage, t, grid, tol));
            stats.answers.count(a);
        }
        if stats.footprint.is_none() {
            stats.footprint = self.backend.footprint();
        }
        answers
    }

    /// The memory the backend's model holds (`local` only).
    pub fn footprint(&self) -> Option<super::efficiency::Footprint> {
        self.backend.footprint()
    }

    /// The rules reasoner (the role seam's stand-in for RMIX uses its scores).
    pub fn reasoner(&self) -> &RulesReasoner {
        &self.rules
    }
}

/// The `local` backend: the GGUF file `file` (`cfg.model`, or its merge with a LoRA) loaded once.
#[cfg(feature = "local-llm")]
fn local_backend(cfg: &LlmConfig, file: &std::path::Path) -> Result<Box<dyn Backend>, LlmError> {
    let engine = super::local::LocalEngine::load(file, &cfg.local)
        .map_err(|e| LlmError::Local(format!("{}: {e}", cfg.model)))?;
    Ok(Box::new(engine))
}

#[cfg(not(feature = "local-llm"))]
fn local_backend(_cfg: &LlmConfig, _file: &std::path::Path) -> Result<Box<dyn Backend>, LlmError> {
    Err(LlmError::Local(
        "this build has no local backend (rebuild with the cargo feature `local-llm`)".into(),
    ))
}
