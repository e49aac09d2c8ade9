//! The one integration-test binary: the library on small seeded scenes and the real `rally` binary.

mod bounds;
mod cli;
mod collect;
mod config;
mod corrupt;

mod docs;
mod dynamics;
mod env;
mod experiment;
mod first_hour;
mod full_disk;
mod gguf;
mod gym;
mod lazy;
mod llm;
mod llm_cli;
#[cfg(feature = "local-llm")]
mod llm_local;
mod llm_real;
mod lora;
mod mappo;
mod mock_server;
mod perf;
mod safety;
mod shard;
mod shipped;
mod sitl;
mod support;
mod teacher;
mod pursuer;
mod ranges;
mod rays;
mod record;
mod rmix;
mod role_sources;
mod round_timeout;
mod setup;
