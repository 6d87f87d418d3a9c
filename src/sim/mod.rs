//! The engine: per-environment state on the GPU and one dispatcher per shader stage. Knows nothing of
//! grasping.

mod jacobian;
mod kinematics;
mod pipeline;
mod state;

pub use state::{Frame, State};

use crate::config::Config;
use crate::gpu::Gpu;
use crate::model::Model;
use anyhow::Result;
use cubecl::server::Handle;

/// The robot model on the GPU and the stages that step it. One per process is typical; states for
/// any number of environments are made from it.
pub struct Sim {
    pub gpu: &'static Gpu,
    pub model: Model,
    /// (n_body) Body: the model, read-only, shared by all environments.
    bodies: Handle,
}

impl Sim {
    pub fn new(cfg: &Config) -> Result<Self> {
        let model = Model::load(&cfg.robot)?;
        Self::from_model(model)
    }

    pub fn from_model(model: Model) -> Result<Self> {
        let gpu = Gpu::get()?;
        let bodies = gpu.upload(&model.bodies);
        Ok(Self { gpu, model, bodies })
    }

    /// A state for `n_env` environments, at qpos = 0 until set.
    pub fn state(&self, n_env: usize) -> State {
        State::new(self.gpu, &self.model, n_env)
    }
}
