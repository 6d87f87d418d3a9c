//! Twin of shaders/kinematics.wgsl: world poses of every body from qpos.

use super::math::{quat_axis_angle, quat_mul, quat_normalize, quat_rotate, add, scale};
use crate::model::gpu::{Body, JNT_HINGE, JNT_SLIDE};

/// qpos (n_env, nq) -> xpos (n_env, n_body, 3), xquat (n_env, n_body, 4).
pub fn kinematics(bodies: &[Body], nq: usize, qpos: &[f32], xpos: &mut [f32], xquat: &mut [f32]) {
    let nb = bodies.len();
    for env in 0..qpos.len() / nq {
        for (b, body) in bodies.iter().enumerate() {
            let mut p = [body.pos[0], body.pos[1], body.pos[2]];
            let mut q = body.quat;
            if body.parent >= 0 {
                let o = env * nb + body.parent as usize;
                let pp = [xpos[o * 3], xpos[o * 3 + 1], xpos[o * 3 + 2]];
                let pq = [xquat[o * 4], xquat[o * 4 + 1], xquat[o * 4 + 2], xquat[o * 4 + 3]];
                p = add(pp, quat_rotate(pq, p));
                q = quat_mul(pq, q);
            }
            let qj = qpos[env * nq + body.qpos_adr as usize];
            let axis = [body.axis[0], body.axis[1], body.axis[2]];
            if body.jnt_type == JNT_HINGE {
                q = quat_mul(q, quat_axis_angle(axis, qj));
            } else if body.jnt_type == JNT_SLIDE {
                p = add(p, quat_rotate(q, scale(axis, qj)));
            }
            let q = quat_normalize(q);
            let o = env * nb + b;
            xpos[o * 3..o * 3 + 3].copy_from_slice(&p);
            xquat[o * 4..o * 4 + 4].copy_from_slice(&q);
        }
    }
}
