//! Twin of shaders/kinematics.wgsl: world poses of every body from qpos.

use super::tree::Tree;
use crate::layout::model::Body;

/// qpos (n_env, nq) -> xpos (n_env, n_body, 3), xquat (n_env, n_body, 4).
pub fn kinematics(bodies: &[Body], nq: usize, qpos: &[f32], xpos: &mut [f32], xquat: &mut [f32]) {
    let nb = bodies.len();
    let mut t = Tree::new(bodies, nq);
    for env in 0..qpos.len() / nq {
        t.q.copy_from_slice(&qpos[env * nq..][..nq]);
        t.fk(bodies);
        for b in 0..nb {
            xpos[(env * nb + b) * 3..][..3].copy_from_slice(&t.xp[b]);
            xquat[(env * nb + b) * 4..][..4].copy_from_slice(&t.xr[b]);
        }
    }
}
