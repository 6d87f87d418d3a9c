//! Twin of shaders/free_box.wgsl: one substep of a free box against the ground, same formulas.

use super::math::{V3, Q, add, cross, dot, quat_conj, quat_mul, quat_normalize, quat_rotate, scale};
use crate::model::gpu::{FreeBox, Opt};

const ITERS: usize = 16;
const MARGIN: f32 = 0.002;
const RECOVERY: f32 = 0.2;

fn mul3(a: V3, b: V3) -> V3 {
    [a[0] * b[0], a[1] * b[1], a[2] * b[2]]
}

fn div3(a: V3, b: V3) -> V3 {
    [a[0] / b[0], a[1] / b[1], a[2] / b[2]]
}

/// World-frame inertia times x, for orientation q.
pub fn inertia_mul(q: Q, inertia: V3, x: V3) -> V3 {
    quat_rotate(q, mul3(inertia, quat_rotate(quat_conj(q), x)))
}

fn inertia_solve(q: Q, inertia: V3, x: V3) -> V3 {
    quat_rotate(q, div3(quat_rotate(quat_conj(q), x), inertia))
}

/// Steps every free box of `boxes` once: `pose` (n, 7) and `vel` (n, 6) in place.
pub fn free_box(opt: &Opt, boxes: &[FreeBox], pose: &mut [f32], vel: &mut [f32]) {
    for (env, b) in boxes.iter().enumerate().filter(|(_, b)| b.free != 0) {
        let (pe, ve) = (&mut pose[env * 7..env * 7 + 7], &mut vel[env * 6..env * 6 + 6]);
        step(opt, b, pe, ve);
    }
}

fn step(opt: &Opt, b: &FreeBox, pose: &mut [f32], vel: &mut [f32]) {
    let h = opt.timestep;
    let mut p: V3 = [pose[0], pose[1], pose[2]];
    let mut q: Q = [pose[3], pose[4], pose[5], pose[6]];
    let mut v = add([vel[0], vel[1], vel[2]], scale(opt.gravity, h));
    let mut w: V3 = [vel[3], vel[4], vel[5]];
    let inv_m = 1.0 / b.mass;

    let mut r = [[0.0f32; 3]; 8];
    let mut target_vn = [0.0f32; 8];
    let mut resp = [[[0.0f32; 3]; 3]; 8];
    let mut inv_k = [[0.0f32; 3]; 8];
    let mut active = [false; 8];
    for k in 0..8 {
        let s = [k & 1, (k >> 1) & 1, (k >> 2) & 1].map(|bit| bit as f32 * 2.0 - 1.0);
        let rk = quat_rotate(q, mul3(b.half, s));
        let z = p[2] + rk[2];
        if z < MARGIN {
            active[k] = true;
            r[k] = rk;
            target_vn[k] = if z >= 0.0 { -z / h } else { -RECOVERY * z / h };
            let arms = [[rk[1], -rk[0], 0.0], [0.0, rk[2], -rk[1]], [-rk[2], 0.0, rk[0]]];
            for d in 0..3 {
                resp[k][d] = inertia_solve(q, b.inertia, arms[d]);
                inv_k[k][d] = inv_m + dot(arms[d], resp[k][d]);
            }
        }
    }

    let mut lam_n = [0.0f32; 8];
    let mut lam_t = [[0.0f32; 2]; 8];
    if active.iter().any(|&a| a) {
        for _ in 0..ITERS {
            for k in (0..8).filter(|&k| active[k]) {
                let un = v[2] + cross(w, r[k])[2];
                let ln = (lam_n[k] + (target_vn[k] - un) / inv_k[k][0]).max(0.0);
                let dn = ln - lam_n[k];
                lam_n[k] = ln;
                v[2] += dn * inv_m;
                w = add(w, scale(resp[k][0], dn));

                let u = add(v, cross(w, r[k]));
                let mut lt = [lam_t[k][0] - u[0] / inv_k[k][1], lam_t[k][1] - u[1] / inv_k[k][2]];
                let limit = b.friction * lam_n[k];
                let len = (lt[0] * lt[0] + lt[1] * lt[1]).sqrt();
                if len > limit {
                    lt = lt.map(|x| x * (limit / len));
                }
                let dt = [lt[0] - lam_t[k][0], lt[1] - lam_t[k][1]];
                lam_t[k] = lt;
                v = add(v, scale([dt[0], dt[1], 0.0], inv_m));
                w = add(w, add(scale(resp[k][1], dt[0]), scale(resp[k][2], dt[1])));
            }
        }
    }

    let momentum = inertia_mul(q, b.inertia, w);
    p = add(p, scale(v, h));
    let dq = quat_mul([0.0, w[0], w[1], w[2]], q);
    q = quat_normalize([0, 1, 2, 3].map(|i| q[i] + 0.5 * h * dq[i]));
    w = inertia_solve(q, b.inertia, momentum);
    pose[..3].copy_from_slice(&p);
    pose[3..].copy_from_slice(&q);
    vel[..3].copy_from_slice(&v);
    vel[3..].copy_from_slice(&w);
}
