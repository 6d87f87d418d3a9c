//! Twin of shaders/jacobian.wgsl: world-frame Jacobian of one body's origin, linear rows first.

use super::tree::Tree;
use crate::layout::model::Body;

/// xpos (n_env, n_body, 3), xquat (n_env, n_body, 4) -> jac (n_env, 6, nv) of body `target`.
pub fn jacobian(bodies: &[Body], nv: usize, target: usize, xpos: &[f32], xquat: &[f32], jac: &mut [f32]) {
    let nb = bodies.len();
    let mut t = Tree::new(bodies, nv);
    for (env, j) in jac.chunks_exact_mut(6 * nv).enumerate() {
        for b in 0..nb {
            t.xp[b] = xpos[(env * nb + b) * 3..][..3].try_into().unwrap();
            t.xr[b] = xquat[(env * nb + b) * 4..][..4].try_into().unwrap();
        }
        t.jacobian(bodies, target, t.xp[target]);
        for d in 0..nv {
            for k in 0..3 {
                j[k * nv + d] = t.jlin[d][k];
                j[(3 + k) * nv + d] = t.jang[d][k];
            }
        }
    }
}
