//! Dispatcher of shaders/free_box.wgsl (twin: src/cpu/free_box.rs).

use super::{Sim, State};

impl Sim {
    /// One substep of every free box against the ground; fixed boxes stay as they are.
    pub fn free_box(&self, s: &State) {
        self.gpu.launch("free_box", s.n_env as u32, &[&s.dims, &self.opt_buf, &s.boxes, &s.box_pose, &s.box_vel]);
    }
}
