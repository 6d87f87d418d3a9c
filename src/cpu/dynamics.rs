//! Twin of shaders/dynamics.wgsl: one physics substep of every environment.

use super::linalg::{chol_factor, chol_solve};
use super::math::{V3, add, cross, dot, quat_rotate, scale, sub};
use super::tree::{Tree, xyz};
use crate::model::gpu::{Body, Dof, JNT_FIXED, JNT_HINGE, Opt};

const LIMIT_ITERS: usize = 16;
const LIMIT_RECOVERY: f32 = 0.2;

/// The step's by-products at the input state, as the shader writes them.
pub struct Outputs<'a> {
    /// (n_env, nv, nv)
    pub qm: &'a mut [f32],
    /// (n_env, nv)
    pub qfrc_bias: &'a mut [f32],
}

fn inertia_world(body: &Body, r: [f32; 4], v: V3) -> V3 {
    let l = quat_rotate([r[0], -r[1], -r[2], -r[3]], v);
    let (d, o) = (body.inertia, body.inertia_off);
    let il = [d[0] * l[0] + o[0] * l[1] + o[1] * l[2], o[0] * l[0] + d[1] * l[1] + o[2] * l[2], o[1] * l[0] + o[2] * l[1] + d[2] * l[2]];
    quat_rotate(r, il)
}

fn mass_matrix(bodies: &[Body], dofs: &[Dof], t: &mut Tree, a: &mut [f32]) {
    let nv = dofs.len();
    a.fill(0.0);
    for (b, body) in bodies.iter().enumerate() {
        let m = body.com_mass[3];
        let c = add(t.xp[b], quat_rotate(t.xr[b], xyz(body.com_mass)));
        t.jacobian(bodies, b, c);
        for i in 0..nv {
            let iw = inertia_world(body, t.xr[b], t.jang[i]);
            for j in 0..=i {
                let v = m * dot(t.jlin[i], t.jlin[j]) + dot(iw, t.jang[j]);
                a[i * nv + j] += v;
                if j != i {
                    a[j * nv + i] += v;
                }
            }
        }
    }
    for (i, d) in dofs.iter().enumerate() {
        a[i * nv + i] += d.armature;
    }
}

fn rne(bodies: &[Body], nv: usize, opt: &Opt, t: &Tree, qd: &[f32], bias: &mut [f32]) {
    let nb = bodies.len();
    let (mut w, mut wd, mut acc) = (vec![[0.0; 3]; nb], vec![[0.0; 3]; nb], vec![[0.0; 3]; nb]);
    let (mut fb, mut nbt) = (vec![[0.0; 3]; nb], vec![[0.0; 3]; nb]);
    for (b, body) in bodies.iter().enumerate() {
        let (mut wp, mut wdp, mut ap, mut op) = ([0.0; 3], [0.0; 3], scale(opt.gravity, -1.0), [0.0; 3]);
        if body.parent >= 0 {
            let p = body.parent as usize;
            (wp, wdp, ap, op) = (w[p], wd[p], acc[p], t.xp[p]);
        }
        let d = sub(t.xp[b], op);
        let (mut wb, mut wdb) = (wp, wdp);
        let mut ab = add(add(ap, cross(wdp, d)), cross(wp, cross(wp, d)));
        if body.jnt_type != JNT_FIXED {
            let s = scale(t.joint_axis(bodies, b), qd[body.dof_adr as usize]);
            if body.jnt_type == JNT_HINGE {
                wb = add(wp, s);
                wdb = add(wdp, cross(wp, s));
            } else {
                ab = add(ab, scale(cross(wp, s), 2.0));
            }
        }
        (w[b], wd[b], acc[b]) = (wb, wdb, ab);
        let r = quat_rotate(t.xr[b], xyz(body.com_mass));
        let f = scale(add(add(ab, cross(wdb, r)), cross(wb, cross(wb, r))), body.com_mass[3]);
        fb[b] = f;
        nbt[b] = add(add(inertia_world(body, t.xr[b], wdb), cross(wb, inertia_world(body, t.xr[b], wb))), cross(r, f));
    }
    for b in (0..nb).rev() {
        let body = &bodies[b];
        if body.jnt_type != JNT_FIXED && (body.dof_adr as usize) < nv {
            let axis = t.joint_axis(bodies, b);
            bias[body.dof_adr as usize] = if body.jnt_type == JNT_HINGE { dot(axis, nbt[b]) } else { dot(axis, fb[b]) };
        }
        if body.parent >= 0 {
            let p = body.parent as usize;
            fb[p] = add(fb[p], fb[b]);
            nbt[p] = add(add(nbt[p], nbt[b]), cross(sub(t.xp[b], t.xp[p]), fb[b]));
        }
    }
}

fn joint_limits(dofs: &[Dof], q: &[f32], h: f32, l: &[f32], v: &mut [f32]) {
    let nv = dofs.len();
    let mut rows = Vec::new(); // (dof, sign, rhs)
    for (i, d) in dofs.iter().enumerate() {
        let rg = d.range;
        if rg[0] > rg[1] {
            continue;
        }
        let qn = q[i] + h * v[i];
        if qn < rg[0] || qn > rg[1] {
            let lower = qn < rg[0];
            let s = if lower { 1.0 } else { -1.0 };
            let e = s * (if lower { rg[0] } else { rg[1] } - q[i]);
            rows.push((i, s, e / h * if e > 0.0 { LIMIT_RECOVERY } else { 1.0 }));
        }
    }
    let cols: Vec<Vec<f32>> = rows
        .iter()
        .map(|&(i, ..)| {
            let mut x = vec![0.0; nv];
            x[i] = 1.0;
            chol_solve(l, nv, &mut x);
            x
        })
        .collect();
    let mut lambda = vec![0.0f32; rows.len()];
    for _ in 0..LIMIT_ITERS {
        for (r, &(i, s, rhs)) in rows.iter().enumerate() {
            let nl = (lambda[r] - (s * v[i] - rhs) / cols[r][i]).max(0.0);
            let dl = (nl - lambda[r]) * s;
            lambda[r] = nl;
            for k in 0..nv {
                v[k] += cols[r][k] * dl;
            }
        }
    }
}

/// qpos, qvel (n_env, nv) advance one substep under PD targets ctrl (n_env, nv).
pub fn dynamics(bodies: &[Body], dofs: &[Dof], opt: &Opt, qpos: &mut [f32], qvel: &mut [f32], ctrl: &[f32], out: Outputs) {
    let nv = dofs.len();
    let h = opt.timestep;
    let mut t = Tree::new(bodies, nv);
    let (mut a, mut x, mut bias) = (vec![0.0; nv * nv], vec![0.0; nv], vec![0.0; nv]);
    for env in 0..qpos.len() / nv {
        let (q, qd) = (&mut qpos[env * nv..][..nv], &mut qvel[env * nv..][..nv]);
        t.q.copy_from_slice(q);
        t.fk(bodies);
        mass_matrix(bodies, dofs, &mut t, &mut a);
        rne(bodies, nv, opt, &t, qd, &mut bias);
        out.qm[env * nv * nv..][..nv * nv].copy_from_slice(&a);
        out.qfrc_bias[env * nv..][..nv].copy_from_slice(&bias);
        for (i, d) in dofs.iter().enumerate() {
            let mut goal = ctrl[env * nv + i];
            if d.range[0] <= d.range[1] {
                goal = goal.clamp(d.range[0], d.range[1]);
            }
            let u = d.kp * (goal - q[i]) - d.kv * qd[i];
            let saturated = d.force_limit > 0.0 && u.abs() >= d.force_limit;
            let uc = if d.force_limit > 0.0 { u.clamp(-d.force_limit, d.force_limit) } else { u };
            x[i] = uc - d.damping * qd[i] - bias[i];
            a[i * nv + i] += h * (d.damping + if saturated { 0.0 } else { d.kv });
        }
        chol_factor(&mut a, nv);
        chol_solve(&a, nv, &mut x);
        for i in 0..nv {
            x[i] = qd[i] + h * x[i];
        }
        joint_limits(dofs, q, h, &a, &mut x);
        for i in 0..nv {
            qd[i] = x[i];
            q[i] += h * x[i];
        }
    }
}
