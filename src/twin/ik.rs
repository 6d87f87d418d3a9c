//! Twins of the IK stages, shaders/ik.wgsl and shaders/ik_solve.wgsl, and of their damped least squares
//! step (written out for the model by src/sim/ik.rs).

use super::linalg::{chol_factor, chol_solve};
use super::math::{V3, dot, length, quat_conj, quat_mul, quat_normalize};
use super::tree::Tree;
use crate::layout::model::{Body, Dof, IkOpt};

const MAX_STEP_POS: f32 = 0.1;
const MAX_STEP_ROT: f32 = 0.5;

/// dls: dq = J^T (J J^T + lambda^2 I)^-1 dx, J's columns `jlin` (linear) and `jang` (angular).
pub fn dls(jlin: &[V3], jang: &[V3], dx: [f32; 6], lambda: f32, dq: &mut [f32]) {
    let nv = dq.len();
    // J J^T in 3x3 blocks, m[col][row] as WGSL's mat3x3: ll = sum jl jl^T, la = sum jl ja^T, aa = sum ja ja^T
    let (mut ll, mut la, mut aa) = ([[0.0f32; 3]; 3], [[0.0f32; 3]; 3], [[0.0f32; 3]; 3]);
    for i in 0..nv {
        let (l, g) = (jlin[i], jang[i]);
        for c in 0..3 {
            for r in 0..3 {
                ll[c][r] += l[r] * l[c];
                la[c][r] += l[r] * g[c];
                aa[c][r] += g[r] * g[c];
            }
        }
    }
    let l2 = lambda * lambda;
    let mut a = [0.0f32; 36];
    for r in 0..3 {
        for c in 0..3 {
            let d = if r == c { l2 } else { 0.0 };
            a[r * 6 + c] = ll[c][r] + d;
            a[r * 6 + c + 3] = la[c][r];
            a[(r + 3) * 6 + c] = la[r][c];
            a[(r + 3) * 6 + c + 3] = aa[c][r] + d;
        }
    }
    let mut x = dx;
    chol_factor(&mut a, 6);
    chol_solve(&a, 6, &mut x);
    for (i, d) in dq.iter_mut().enumerate() {
        *d = dot(jlin[i], [x[0], x[1], x[2]]) + dot(jang[i], [x[3], x[4], x[5]]);
    }
}

/// dls within the joint ranges, on the Jacobian in `t` at its q: a dof whose target q + dq leaves
/// its range stops at the bound, and the hand motion it leaves undone is solved again by the other
/// dofs, its column removed. Clamping the target alone (the PD does) lets that motion go missing:
/// near the base the elbow sits at its limit and the hand stalled 5 cm short of the box, however the
/// policy pushed (docs/experiments/teacher.md, stop 55). The second solve always runs, so where no dof
/// is held (or `ranges` is off: the reference's step) it repeats the first.
pub fn dls_within(t: &Tree, dofs: &[Dof], ranges: bool, dx: [f32; 6], lambda: f32, dq: &mut [f32]) {
    dls(&t.jlin, &t.jang, dx, lambda, dq);
    let (mut jlin, mut jang, mut rest) = (t.jlin.clone(), t.jang.clone(), dx);
    let mut held = vec![None; dq.len()];
    for (i, d) in dofs.iter().enumerate() {
        let [lo, hi] = d.range;
        let v = t.q[i] + dq[i];
        if ranges && lo <= hi && (v < lo || v > hi) {
            let step = v.clamp(lo, hi) - t.q[i];
            for a in 0..3 {
                rest[a] -= t.jlin[i][a] * step;
                rest[a + 3] -= t.jang[i][a] * step;
            }
            (jlin[i], jang[i], held[i]) = ([0.0; 3], [0.0; 3], Some(step));
        }
    }
    dls(&jlin, &jang, rest, lambda, dq);
    for (d, h) in dq.iter_mut().zip(held) {
        if let Some(step) = h {
            *d += step;
        }
    }
}

/// ik.wgsl: qpos (n_env, nv), action (n_env, 6) -> ctrl (n_env, nv), within the ranges of `dofs`.
pub fn ik_step(bodies: &[Body], dofs: &[Dof], hand: usize, opt: &IkOpt, qpos: &[f32], action: &[f32], ctrl: &mut [f32]) {
    let nv = dofs.len();
    let mut t = Tree::new(bodies, nv);
    let mut dq = vec![0.0; nv];
    for env in 0..qpos.len() / nv {
        t.q.copy_from_slice(&qpos[env * nv..][..nv]);
        t.fk(bodies);
        t.jacobian(bodies, hand, t.xp[hand]);
        let dx: [f32; 6] = std::array::from_fn(|a| action[env * 6 + a] * opt.action_scale);
        dls_within(&t, dofs, opt.ranges != 0, dx, opt.damping, &mut dq);
        for i in 0..nv {
            let finger = i == opt.finger0 as usize || i == opt.finger1 as usize;
            ctrl[env * nv + i] = if finger { opt.gripper } else { t.q[i] + dq[i] };
        }
    }
}

/// Rotation vector (axis * angle, world) that turns `cur` into `want`.
pub fn rotation_error(want: [f32; 4], cur: [f32; 4]) -> V3 {
    let mut e = quat_mul(want, quat_conj(cur));
    if e[0] < 0.0 {
        e = e.map(|x| -x);
    }
    let s = (e[1] * e[1] + e[2] * e[2] + e[3] * e[3]).sqrt();
    if s < 1e-12 {
        return [2.0 * e[1], 2.0 * e[2], 2.0 * e[3]];
    }
    let k = 2.0 * s.atan2(e[0]) / s;
    [e[1] * k, e[2] * k, e[3] * k]
}

fn clamp_len(v: V3, m: f32) -> V3 {
    let l = length(v);
    if l > m { v.map(|x| x * (m / l)) } else { v }
}

/// ik_solve.wgsl: start qpos (n_env, nv), goal (n_env, 7) -> solution (n_env, nv), converged (n_env),
/// ctrl (n_env, nv): the solution with the fingers at opt.gripper.
#[allow(clippy::too_many_arguments)] // the shader's bindings, in order
pub fn ik_solve(
    bodies: &[Body],
    dofs: &[Dof],
    hand: usize,
    opt: &IkOpt,
    qpos: &[f32],
    goal: &[f32],
    solution: &mut [f32],
    converged: &mut [f32],
    ctrl: &mut [f32],
) {
    let nv = dofs.len();
    let mut t = Tree::new(bodies, nv);
    let mut dq = vec![0.0; nv];
    for env in 0..qpos.len() / nv {
        t.q.copy_from_slice(&qpos[env * nv..][..nv]);
        let g = &goal[env * 7..][..7];
        let (tp, tq) = ([g[0], g[1], g[2]], quat_normalize([g[3], g[4], g[5], g[6]]));
        let mut ok = 0.0;
        for it in 0..=opt.max_iter {
            t.fk(bodies);
            let hp = t.xp[hand];
            let ep = [tp[0] - hp[0], tp[1] - hp[1], tp[2] - hp[2]];
            let er = rotation_error(tq, t.xr[hand]);
            if length(ep) < opt.pos_tol && length(er) < opt.rot_tol {
                ok = 1.0;
                break;
            }
            if it == opt.max_iter {
                break;
            }
            t.jacobian(bodies, hand, hp);
            let (sp, sr) = (clamp_len(ep, MAX_STEP_POS), clamp_len(er, MAX_STEP_ROT));
            dls(&t.jlin, &t.jang, [sp[0], sp[1], sp[2], sr[0], sr[1], sr[2]], opt.damping, &mut dq);
            for (i, d) in dofs.iter().enumerate() {
                let v = t.q[i] + dq[i];
                t.q[i] = if d.range[0] <= d.range[1] { v.clamp(d.range[0], d.range[1]) } else { v };
            }
        }
        solution[env * nv..][..nv].copy_from_slice(&t.q);
        for (i, c) in ctrl[env * nv..][..nv].iter_mut().enumerate() {
            *c = if i == opt.finger0 as usize || i == opt.finger1 as usize { opt.gripper } else { t.q[i] };
        }
        converged[env] = ok;
    }
}
