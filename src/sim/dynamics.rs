//! Dispatcher of shaders/dynamics.wgsl (twin: src/cpu/dynamics.rs).

use super::{Sim, State};

impl Sim {
    /// One physics substep of all environments: qpos, qvel advance; qm, qfrc_bias are refreshed.
    pub fn dynamics(&self, s: &State) {
        self.gpu.launch(
            "dynamics",
            s.n_env as u32,
            &[&s.dims, &self.bodies, &self.dofs, &self.opt_buf, &s.qpos, &s.qvel, &s.ctrl, &s.qm, &s.qfrc_bias],
        );
    }
}
