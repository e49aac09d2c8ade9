//! The core every job of the runner shares: the hierarchical episode loop ([`episode`]), what a
//! run builds once before its first episode ([`setup`], [`policies`]), recording episodes as they
//! run ([`recording`]), run directories ([`run_dir`]) and the step-by-step environment of
//! learners outside rally ([`gym`], the core of the Python binding).
//!
//! The lowest folder of the runner: it imports no other runner folder.

pub mod episode;
pub mod gym;
pub mod policies;
pub mod recording;
pub mod run_dir;
pub mod setup;
