//! Entry points written at run time for the model's tree: the stages of the control step, whose
//! per-thread state would otherwise live in arrays indexed by body and dof (dynamics.wgsl,
//! collide.wgsl, solve.wgsl, ik.wgsl, ik_solve.wgsl, grasp_task.wgsl). Their dispatchers append the
//! `fn main` written here to the stage's static part, which holds the bindings and the formulas that
//! do not depend on the tree.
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
use crate::layout::model::{JNT_FIXED, JNT_HINGE};
use crate::model::Model;

/// One indented line of an entry point, `format!`-style.
macro_rules! wgsl {
    ($o:expr, $($t:tt)*) => {{
        use std::fmt::Write as _;
        writeln!($o, "    {}", format_args!($($t)*)).unwrap()
    }};
}
pub(crate) use wgsl;

/// The stage `name`'s static part (shaders/<name>.wgsl) completed with `fn main`: the environment's
/// guard, its joint positions q{i} (qpos is the stage's binding; `var`, as the full IK iterates on
/// them), then what `body` writes.
pub(crate) fn stage(name: &'static str, model: &Model, body: impl FnOnce(&mut String)) -> Generated {
    let mut o = String::from(crate::gpu::shaders::source(name));
    o.push_str("\n@compute @workgroup_size(64)\nfn main(@builtin(global_invocation_id) gid: vec3<u32>) {\n    let env = gid.x;\n    if env >= dims.n_env {\n        return;\n    }\n");
    for i in 0..model.nq {
        wgsl!(o, "var q{i} = qpos[env * {}u + {i}u];", model.nq);
    }
    body(&mut o);
    o.push_str("}\n");
    Generated::new(name, o)
}

/// tree_fk written out: body b's world origin xp{b} and orientation xr{b}, from q{i}.
pub(crate) fn fk(o: &mut String, model: &Model) {
    for (b, body) in model.bodies.iter().enumerate() {
        match usize::try_from(body.parent) {
            Err(_) => wgsl!(o, "var xp{b} = bodies[{b}].pos.xyz;\n    var r{b} = bodies[{b}].quat;"),
            Ok(p) => {
                wgsl!(o, "var xp{b} = xp{p} + quat_rotate(xr{p}, bodies[{b}].pos.xyz);\n    var r{b} = quat_mul(xr{p}, bodies[{b}].quat);")
            }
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

/// tree_jacobian written out for `point` (a WGSL expression, world) fixed to body `b`: the columns
/// jl{i} (d point / dq_i) and ja{i} (angular) of the dofs on b's path to the root, which it returns
/// in ascending order; every other column is zero and not written.
pub(crate) fn jacobian(o: &mut String, model: &Model, b: usize, point: &str) -> Vec<usize> {
    let mut dofs = Vec::new();
    let mut k = Some(b);
    while let Some(kb) = k {
        let body = &model.bodies[kb];
        if body.jnt_type != JNT_FIXED {
            let d = body.dof_adr as usize;
            match body.jnt_type {
                JNT_HINGE => {
                    wgsl!(o, "let ja{d} = quat_rotate(xr{kb}, bodies[{kb}].axis.xyz);\n    let jl{d} = cross(ja{d}, {point} - xp{kb});")
                }
                _ => wgsl!(o, "let jl{d} = quat_rotate(xr{kb}, bodies[{kb}].axis.xyz);\n    let ja{d} = vec3<f32>(0.0);"),
            }
            dofs.push(d);
        }
        k = usize::try_from(body.parent).ok();
    }
    dofs.sort_unstable();
    dofs
}

/// The Cholesky factorisation written out, in its twin's order (src/twin/linalg.rs, chol_factor): the
/// lower triangle a{i}_{j}, i >= j, of an n x n symmetric positive definite matrix becomes its
/// factor L, in place.
pub(crate) fn cholesky(o: &mut String, n: usize) {
    for j in 0..n {
        wgsl!(o, "var piv{j} = a{j}_{j};");
        for k in 0..j {
            wgsl!(o, "piv{j} -= a{j}_{k} * a{j}_{k};");
        }
        wgsl!(o, "a{j}_{j} = sqrt(max(piv{j}, 1e-20));");
        for i in j + 1..n {
            for k in 0..j {
                wgsl!(o, "a{i}_{j} -= a{i}_{k} * a{j}_{k};");
            }
            wgsl!(o, "a{i}_{j} = a{i}_{j} / a{j}_{j};");
        }
    }
}

/// chol_solve written out: x{i} <- (L L^T)^-1 x{i}, with L from `cholesky`.
pub(crate) fn chol_solve(o: &mut String, n: usize) {
    for i in 0..n {
        for k in 0..i {
            wgsl!(o, "x{i} -= a{i}_{k} * x{k};");
        }
        wgsl!(o, "x{i} = x{i} / a{i}_{i};");
    }
    for i in (0..n).rev() {
        for k in i + 1..n {
            wgsl!(o, "x{i} -= a{k}_{i} * x{k};");
        }
        wgsl!(o, "x{i} = x{i} / a{i}_{i};");
    }
}
