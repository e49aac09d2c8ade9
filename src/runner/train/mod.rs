//! The training loops: the value-decomposition learners of `rally train-rmix` and
//! `train-cihrl` ([`q`], with its decision-step [`transitions`], its reported rows and summary
//! [`q_summary`] and its curves [`plot`]), the MAPPO goal policies of `rally train-mappo`
//! ([`mappo`]) and the PPO pursuer of `rally train-pursuer` ([`pursuer`], its episodes in
//! [`rollout`]).
//!
//! Imports the runner's `run` only.

pub mod mappo;
pub mod plot;
pub mod pursuer;
pub mod q;
pub mod q_summary;
pub mod rollout;
pub mod transitions;
