//! `rally`: simulate, train and evaluate LLM-driven UAV swarms (the RALLY paper's DS-CEFC task).
//!
//! Modules are ranked; a module only uses modules of lower rank (see docs/architecture.md, "Module ranks"):
//! `check`/`math`/`rng`/`fsio` -> `world` -> `dynamics` -> `control` -> `env` -> `decision` -> `llm`/`nn`/`sitl` ->
//! `policy`/`record` -> `sft` -> `learn` -> `runner` -> `cli`,
//! with `config` gathering every `XxxConfig`.

pub mod check;
pub mod math;
pub mod rng;
pub(crate) mod fsio;
pub mod world;
pub mod dynamics;
pub mod control;
pub mod env;
pub mod decision;
pub mod reason;
pub mod llm;
pub mod nn;
pub(crate) mod sitl;
pub mod policy;
pub mod record;
pub(crate) mod sft;
pub mod learn;
pub mod runner;
pub mod config;
pub mod cli;
