//! Learning: what the learners need of an environment (env.rs), the teacher's networks and PPO, the
//! student and behaviour cloning (bc.rs),
//! training loop with its logs and checkpoints.

pub mod bc;
pub mod checkpoint;
pub mod conv;
pub mod distill;
pub mod env;
pub mod import;
pub mod keypoints;
pub mod linear;
pub mod nets;
pub mod norm;
pub mod ppo;
pub mod runner;
pub mod tensorboard;
