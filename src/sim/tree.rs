//! Entry points written at run time for the model's tree: the stages whose per-thread state would
//! otherwise live in arrays indexed by body and dof (dynamics.wgsl, collide.wgsl). Their dispatchers
//! append the `fn main` written here to the stage's static part, which holds the bindings and the
//! formulas that do not depend on the tree.
//!
//! Why: a per-thread array stays in registers only where every index is a constant. The generic
//! walks of shared/tree.wgsl index by body, parent and dof (`xp[bodies[b].parent]`), so each such
//! array lives in memory, every access a gather or a masked scatter over the SIMD lanes on llvmpipe
//! (local memory on a GPU), and nothing unrolls the loops (their bounds come from a buffer). Written
//! out with each body, parent, joint type and dof a literal, every pose and dynamics quantity is a
//! named scalar. Only the tree's shape is baked in: the numbers (masses, axes, gains, geoms' sizes)
//! are still read from the model's buffers, at addresses uniform across threads. The formulas and
//! their order are the generic walks', which the CPU twins keep.

use crate::gpu::Generated;
use crate::model::Model;
use crate::model::gpu::{JNT_FIXED, JNT_HINGE};

/// One indented line of an entry point, `format!`-style.
macro_rules! wgsl {
    ($o:expr, $($t:tt)*) => {{
        use std::fmt::Write as _;
        writeln!($o, "    {}", format_args!($($t)*)).unwrap()
    }};
}
pub(super) use wgsl;

/// The stage `name`'s static part (shaders/<name>.wgsl) completed with `fn main`: the environment's
/// guard, its joint positions q{i} (qpos is the stage's binding), then what `body` writes.
pub(super) fn stage(name: &'static str, model: &Model, body: impl FnOnce(&mut String)) -> Generated {
    let mut o = String::from(crate::gpu::shaders::source(name));
    o.push_str("\n@compute @workgroup_size(64)\nfn main(@builtin(global_invocation_id) gid: vec3<u32>) {\n    let env = gid.x;\n    if env >= dims.n_env {\n        return;\n    }\n");
    for i in 0..model.nq {
        wgsl!(o, "let q{i} = qpos[env * {}u + {i}u];", model.nq);
    }
    body(&mut o);
    o.push_str("}\n");
    Generated::new(name, o)
}

/// tree_fk written out: body b's world origin xp{b} and orientation xr{b}, from q{i}.
pub(super) fn fk(o: &mut String, model: &Model) {
    for (b, body) in model.bodies.iter().enumerate() {
        match usize::try_from(body.parent) {
            Err(_) => wgsl!(o, "var xp{b} = bodies[{b}].pos.xyz;\n    var r{b} = bodies[{b}].quat;"),
            Ok(p) => wgsl!(o, "var xp{b} = xp{p} + quat_rotate(xr{p}, bodies[{b}].pos.xyz);\n    var r{b} = quat_mul(xr{p}, bodies[{b}].quat);"),
        }
        let qj = body.qpos_adr;
        match body.jnt_type {
            JNT_FIXED => {}
            JNT_HINGE => wgsl!(o, "r{b} = quat_mul(r{b}, quat_axis_angle(bodies[{b}].axis.xyz, q{qj}));"),
            _ => wgsl!(o, "xp{b} = xp{b} + quat_rotate(r{b}, bodies[{b}].axis.xyz * q{qj});"),
        }
        wgsl!(o, "let xr{b} = quat_normalize(r{b});");
    }
}
