//! The one integration-test binary: the library on small seeded scenes and the real `rally` binary.

mod cli;
mod config;
mod dynamics;
mod env;
mod llm;
mod llm_cli;
mod llm_real;
mod mock_server;
mod safety;
mod record;
mod rmix;
