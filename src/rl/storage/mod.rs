//! What the learners learn from: the teacher's rollout, the student's replay buffer and its file.

pub mod replay;
pub mod rollout;

pub use replay::{Batch, Buffer};
pub use rollout::Rollout;
