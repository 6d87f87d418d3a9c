//! Dispatcher of shaders/kinematics.wgsl (twin: src/twin/kinematics.rs).

use super::{Sim, State};

impl Sim {
    /// xpos, xquat of every body from qpos, all environments.
    pub fn kinematics(&self, s: &State) {
        self.gpu.launch("kinematics", s.n_env as u32, &[&s.dims, &self.bodies, &s.qpos, &s.xpos, &s.xquat]);
    }
}
