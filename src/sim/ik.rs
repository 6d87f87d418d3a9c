//! Dispatchers of shaders/ik.wgsl and shaders/ik_solve.wgsl (twin: src/cpu/ik.rs).

use super::{Sim, State};
use cubecl::server::Handle;

impl Sim {
    /// The action IK: `action` (n_env, 6) -> `s.ctrl` (one damped-least-squares step, fingers to the
    /// gripper target), for all environments.
    pub fn ik_step(&self, s: &State, action: &Handle) {
        self.gpu.launch("ik", s.n_env as u32, &[&s.dims_hand, &self.bodies, &self.ik_opt_buf, &s.qpos, action, &s.ctrl]);
    }

    /// The full IK from the current qpos to the hand poses in `s.ik_goal`: writes `s.ik_solution`,
    /// `s.ik_converged`, and as PD targets `s.ctrl` (the solution, fingers open).
    pub fn ik_solve(&self, s: &State) {
        self.reach(s, false);
    }

    /// The scripted phases' step (the grasp-and-lift routine, evaluation): PD targets `s.ctrl` that put
    /// the hand at `s.ik_goal`, by the full IK from the current qpos, with the gripper open
    /// (control.gripper_open) or closed (control.gripper_closed). Follow with `physics`.
    pub fn reach(&self, s: &State, closed: bool) {
        let opt = if closed { &self.ik_closed_buf } else { &self.ik_opt_buf };
        self.gpu.launch(
            "ik_solve",
            s.n_env as u32,
            &[&s.dims_hand, &self.bodies, opt, &s.qpos, &self.dofs, &s.ik_goal, &s.ik_solution, &s.ik_converged, &s.ctrl],
        );
    }
}
