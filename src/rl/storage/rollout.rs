//! Stage 1's experience: one rollout of every environment, on the networks' device.

use burn::tensor::Tensor;

/// One rollout: `steps_per_env` transitions of every environment, all on the network device.
#[derive(Default)]
pub struct Rollout {
    pub obs: Vec<Tensor<2>>,
    pub actions: Vec<Tensor<2>>,
    pub log_probs: Vec<Tensor<1>>,
    pub values: Vec<Tensor<1>>,
    pub means: Vec<Tensor<2>>,
    /// Rewards with time-outs bootstrapped: r + gamma V(s) where the episode hit the time limit.
    pub rewards: Vec<Tensor<1>>,
    pub dones: Vec<Tensor<1>>,
}
