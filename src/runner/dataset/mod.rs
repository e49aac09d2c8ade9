//! Fine-tuning data: teacher-data collection of `rally collect-gpt` ([`collect`]) and the
//! LLaMA-Factory export of `rally export-sft` ([`export`]).
//!
//! Imports the runner's `run` only.

pub mod collect;
pub mod export;
