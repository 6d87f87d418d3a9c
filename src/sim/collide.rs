//! Dispatcher of shaders/collide.wgsl (twin: src/cpu/collide.rs).

use super::{Sim, State};

impl Sim {
    /// The narrow phase of all environments at their current qpos and box pose: `s.contacts`, `s.ncon`.
    pub fn collide(&self, s: &State) {
        self.gpu.launch(
            "collide",
            s.n_env as u32,
            &[&s.dims, &self.bodies, &self.geoms, &self.opt_buf, &s.qpos, &s.boxes, &s.box_pose, &s.contacts, &s.ncon],
        );
    }
}
