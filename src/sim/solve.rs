//! Dispatcher of shaders/solve.wgsl (twin: src/cpu/solve.rs).

use super::{Sim, State};

impl Sim {
    /// Joint limits and contacts on `dynamics`' velocity, then one substep of qpos, qvel and the box.
    pub fn solve(&self, s: &State) {
        self.gpu.launch(
            "solve",
            s.n_env as u32,
            &[
                &s.dims,
                &self.bodies,
                &self.dofs,
                &self.opt_buf,
                &s.qpos,
                &s.qvel,
                &s.qvel_smooth,
                &s.qld,
                &s.boxes,
                &s.box_pose,
                &s.box_vel,
                &s.contacts,
                &s.ncon,
                &s.efc,
                &s.impulse,
            ],
        );
    }
}
