//! Dispatcher of shaders/jacobian.wgsl (twin: src/twin/jacobian.rs).

use super::{Sim, State};

impl Sim {
    /// The hand Jacobian from xpos, xquat, all environments.
    pub fn hand_jacobian(&self, s: &State) {
        self.gpu.launch("jacobian", s.n_env as u32, &[&s.dims_hand, &self.bodies, &s.xpos, &s.xquat, &s.hand_jac]);
    }
}
