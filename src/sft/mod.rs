//! Fine-tuning data from episode logs (the paper's Algorithm 2 and Eq. QualityEvaluation): the
//! candidate samples of a log ([`samples_of`]: one per recorded LLM call with prompts, with the
//! reward that followed), their Check score ([`check()`]), and the LLaMA-Factory ShareGPT dataset
//! they become ([`Dataset`], [`dataset_info`]). Reading and writing files is the runner's
//! (`runner::export_sft`).
//!
//! Rank 7: uses `record` (the logs) and `llm` (reading answers).

mod check;
mod config;
mod dataset;
mod samples;

pub use config::SftConfig;
pub use dataset::{Dataset, dataset_info};
pub use samples::samples_of;
