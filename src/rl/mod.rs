//! Learning: what the learners need of an environment (env.rs); PPO and BC build on it.

pub mod env;
