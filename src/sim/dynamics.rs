//! Dispatcher of shaders/dynamics.wgsl (twin: src/cpu/dynamics.rs).

use super::{Sim, State};

impl Sim {
    /// The smooth dynamics of one substep of all environments: qm, qfrc_bias at the current state,
    /// and qvel_smooth, qld for `solve` (the state itself is left as it is).
    pub fn dynamics(&self, s: &State) {
        self.gpu.launch(
            "dynamics",
            s.n_env as u32,
            &[&s.dims, &self.bodies, &self.dofs, &self.opt_buf, &s.qpos, &s.qvel, &s.ctrl, &s.qm, &s.qfrc_bias, &s.qvel_smooth, &s.qld],
        );
    }
}
