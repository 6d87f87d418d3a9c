//! The environment interface of the learners: batched, on the device, Burn tensors in and out. PPO and
//! BC see only this, never the task behind it.

use anyhow::Result;
use burn::tensor::Tensor;

/// Observation groups by name (e.g. "policy" for the teacher's privileged state), each (n_env, dim).
pub struct Observations(pub Vec<(&'static str, Tensor<2>)>);

impl Observations {
    pub fn get(&self, group: &str) -> Option<&Tensor<2>> {
        self.0.iter().find(|(g, _)| *g == group).map(|(_, t)| t)
    }

    /// The "policy" group, the one every learner and evaluation acts on.
    pub fn policy(&self) -> Result<Tensor<2>> {
        self.get("policy").cloned().ok_or_else(|| anyhow::anyhow!("no policy observations"))
    }
}

/// What one step returns, every tensor (n_env). Flags are 0.0 / 1.0.
pub struct Step {
    /// After the reset of the environments that are done.
    pub obs: Observations,
    /// Computed before any reset.
    pub reward: Tensor<1>,
    pub done: Tensor<1>,
    /// The time-limit part of `done` (for value bootstrapping).
    pub time_out: Tensor<1>,
    /// Episodes that ended this step: length (steps) where done, else 0.
    pub episode_length: Tensor<1>,
    /// Their total reward where done, else 0.
    pub episode_return: Tensor<1>,
    /// Per reward term, the ended episode's sum divided by the episode duration (s), where done.
    pub episode_sums: Vec<(&'static str, Tensor<1>)>,
}

/// A batch of environments stepped together. The tensors returned view the environment's own
/// buffers: they hold until the next `step` or `reset`; copy (on the device) what must outlive it.
pub trait VecEnv {
    fn num_envs(&self) -> usize;
    fn num_actions(&self) -> usize;
    /// (group name, width) of every observation group.
    fn obs_groups(&self) -> Vec<(&'static str, usize)>;
    /// Resets every environment; with `spread_episodes`, episode counters start at random lengths so
    /// that resets spread out over time.
    fn reset(&mut self, spread_episodes: bool) -> Result<Observations>;
    /// Control steps after which an episode ends by the time limit.
    fn episode_steps(&self) -> usize;
    /// Applies actions (n_env, num_actions) for one control step.
    fn step(&mut self, actions: Tensor<2>) -> Result<Step>;
}

/// What the student sees of the current state (after the last step's resets). The tensors view the
/// environment's buffers, like `Step`'s: they hold until the next `step`, `reset` or `vision`.
pub struct Vision {
    /// (n_env, 3 * cameras, H, W): the cameras' RGB in [0, 1], cameras in order.
    pub images: Tensor<4>,
    /// (n_env, 7): the hand's position and quaternion (w, x, y, z).
    pub hand: Tensor<2>,
    /// (n_env, 7): the box's pose; privileged, only the pose head's training target.
    pub box_pose: Tensor<2>,
}

/// An environment whose state can also be seen through cameras (the student's input).
pub trait VisionEnv: VecEnv {
    /// (3 * cameras, H, W) of `Vision::images`.
    fn image_shape(&self) -> [usize; 3];
    fn vision(&mut self) -> Result<Vision>;
}
