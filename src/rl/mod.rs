//! Learning, laid out as rsl_rl's: what the learners need of an environment (env.rs); the networks
//! (networks/: the teacher's actor and critic, the student); the algorithms (algorithms/: PPO,
//! behaviour cloning, their optimiser pieces); what they learn from (storage/: the rollout, the
//! replay buffer); the training loops (runners/); and the files they write and read: checkpoints,
//! TensorBoard events, rsl_rl's PyTorch checkpoints.

pub mod algorithms;
pub mod checkpoint;
pub mod crc32c;
pub mod distributed;
pub mod env;
pub mod import;
pub mod networks;
pub mod runners;
pub mod storage;
pub mod tensorboard;
#[cfg(test)]
pub(crate) mod testing;

/// The recipe's two stages: the PPO teacher on privileged state (rl), the vision student (bc).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq)]
pub enum Stage {
    Rl,
    Bc,
}

impl Stage {
    /// The log folder's suffix: logs/<experiment>_<stage>.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Rl => "rl",
            Stage::Bc => "bc",
        }
    }

    /// Its log folder under `logs`: logs/<experiment>_<stage>.
    pub fn dir(self, logs: &std::path::Path, experiment: &str) -> std::path::PathBuf {
        logs.join(format!("{experiment}_{}", self.name()))
    }

    /// Its checkpoints' file prefix: model_<iter>.ckpt, checkpoint_<iter>.ckpt.
    pub fn checkpoints(self) -> &'static str {
        match self {
            Stage::Rl => checkpoint::TEACHER,
            Stage::Bc => checkpoint::STUDENT,
        }
    }
}
