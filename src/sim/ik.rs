//! Dispatchers of shaders/ik.wgsl and shaders/ik_solve.wgsl (twin: src/cpu/ik.rs).

use super::{Sim, State};
use cubecl::server::Handle;

impl Sim {
    /// The action IK: `action` (n_env, 6) -> `s.ctrl` (one damped-least-squares step, fingers to the
    /// gripper target), for all environments.
    pub fn ik_step(&self, s: &State, action: &Handle) {
        self.gpu.launch("ik", s.n_env as u32, &[&s.dims_hand, &self.bodies, &self.ik_opt_buf, &s.qpos, action, &s.ctrl]);
    }

    /// The full IK from the current qpos to the hand poses in `s.ik_goal`: writes `s.ik_solution` and
    /// `s.ik_converged`.
    pub fn ik_solve(&self, s: &State) {
        self.gpu.launch(
            "ik_solve",
            s.n_env as u32,
            &[&s.dims_hand, &self.bodies, &self.dofs, &self.ik_opt_buf, &s.qpos, &s.ik_goal, &s.ik_solution, &s.ik_converged],
        );
    }
}
