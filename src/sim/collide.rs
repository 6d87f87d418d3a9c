//! Dispatcher of shaders/collide.wgsl (twin: src/twin/collide.rs), and the stage's entry point, written
//! for the model's tree and geoms (src/sim/tree.rs says why).

use super::tree::{self, wgsl};
use super::{Sim, State};
use crate::gpu::Generated;
use crate::layout::model::{GEOM_BOX, Geom};
use crate::model::Model;

impl Sim {
    /// The narrow phase of all environments at their current qpos and box pose: `s.contacts`, `s.ncon`.
    pub fn collide(&self, s: &State) {
        self.gpu.launch_generated(
            &self.collide_shader,
            s.n_env as u32,
            &[&s.dims, &self.bodies, &self.geoms, &self.opt_buf, &s.qpos, &s.boxes, &s.box_pose, &s.contacts, &s.ncon],
        );
    }
}

/// shaders/collide.wgsl completed with its entry point for `model`, whose geoms buffer is `geoms`.
pub(super) fn shader(model: &Model, geoms: &[Geom]) -> Generated {
    tree::stage("collide", model, |o| {
        tree::fk(o, model);
        wgsl!(o, "begin(env);");
        for (g, geom) in geoms.iter().enumerate() {
            let (f, b) = (if geom.kind == GEOM_BOX { "box_geom" } else { "round_geom" }, geom.body);
            wgsl!(o, "{f}({g}u, xp{b} + quat_rotate(xr{b}, geoms[{g}].pos.xyz), quat_mul(xr{b}, geoms[{g}].quat));");
        }
        wgsl!(o, "ncon[env] = n_found;");
    })
}
