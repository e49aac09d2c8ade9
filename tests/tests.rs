//! The one integration-test binary: the library on small seeded scenes and the real `rally` binary.

mod cli;
mod config;
mod env;
mod safety;
