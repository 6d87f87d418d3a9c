//! Twin of shaders/jacobian.wgsl: world-frame Jacobian of one body's origin, linear rows first.

use super::math::{cross, quat_rotate, sub};
use crate::model::gpu::{Body, JNT_FIXED, JNT_HINGE};

/// xpos (n_env, n_body, 3), xquat (n_env, n_body, 4) -> jac (n_env, 6, nv) of body `target`.
pub fn jacobian(bodies: &[Body], nv: usize, target: usize, xpos: &[f32], xquat: &[f32], jac: &mut [f32]) {
    let nb = bodies.len();
    let pos = |env: usize, b: usize| -> [f32; 3] { xpos[(env * nb + b) * 3..][..3].try_into().unwrap() };
    let quat = |env: usize, b: usize| -> [f32; 4] { xquat[(env * nb + b) * 4..][..4].try_into().unwrap() };
    for (env, j) in jac.chunks_exact_mut(6 * nv).enumerate() {
        j.fill(0.0);
        let tp = pos(env, target);
        let mut b = target as i32;
        while b >= 0 {
            let body = &bodies[b as usize];
            let d = body.dof_adr as usize;
            if body.jnt_type != JNT_FIXED && d < nv {
                let axis = quat_rotate(quat(env, b as usize), [body.axis[0], body.axis[1], body.axis[2]]);
                let (lin, ang) = if body.jnt_type == JNT_HINGE {
                    (cross(axis, sub(tp, pos(env, b as usize))), axis)
                } else {
                    (axis, [0.0; 3])
                };
                for k in 0..3 {
                    j[k * nv + d] = lin[k];
                    j[(3 + k) * nv + d] = ang[k];
                }
            }
            b = body.parent;
        }
    }
}
