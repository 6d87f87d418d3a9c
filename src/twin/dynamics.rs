//! Twin of shaders/dynamics.wgsl: one physics substep of every environment.

use super::linalg::{chol_factor, chol_solve};
use super::math::{V3, add, cross, dot, quat_rotate, scale, sub};
use super::tree::{Tree, xyz};
use crate::layout::model::{Body, Dof, JNT_FIXED, JNT_HINGE, Opt};

/// What the shader writes, all at the input state.
pub struct Outputs<'a> {
    /// (n_env, nv, nv)
    pub qm: &'a mut [f32],
    /// (n_env, nv)
    pub qfrc_bias: &'a mut [f32],
    /// (n_env, nv)
    pub qvel_smooth: &'a mut [f32],
    /// (n_env, nv, nv)
    pub qld: &'a mut [f32],
}

/// 3x3 matrix as three columns, as WGSL's mat3x3.
type M3 = [V3; 3];

fn m3_mul_v(m: &M3, v: V3) -> V3 {
    add(add(scale(m[0], v[0]), scale(m[1], v[1])), scale(m[2], v[2]))
}

fn m3_mul(a: &M3, b: &M3) -> M3 {
    [m3_mul_v(a, b[0]), m3_mul_v(a, b[1]), m3_mul_v(a, b[2])]
}

fn m3_transpose(m: &M3) -> M3 {
    std::array::from_fn(|c| std::array::from_fn(|r| m[r][c]))
}

fn m3_add(a: &M3, b: &M3) -> M3 {
    std::array::from_fn(|c| add(a[c], b[c]))
}

/// Motion of body b's joint per unit qdot: (angular velocity, velocity of the world origin point).
fn motion(bodies: &[Body], t: &Tree, b: usize) -> (V3, V3) {
    let a = t.joint_axis(bodies, b);
    if bodies[b].jnt_type == JNT_HINGE { (a, cross(t.xp[b], a)) } else { ([0.0; 3], a) }
}

fn body_inertia(body: &Body, r: [f32; 4]) -> M3 {
    let rm: M3 = [quat_rotate(r, [1.0, 0.0, 0.0]), quat_rotate(r, [0.0, 1.0, 0.0]), quat_rotate(r, [0.0, 0.0, 1.0])];
    let (d, o) = (body.inertia, body.inertia_off);
    let ib: M3 = [[d[0], o[0], o[1]], [o[0], d[1], o[2]], [o[1], o[2], d[2]]];
    m3_mul(&m3_mul(&rm, &ib), &m3_transpose(&rm))
}

/// Composite rigid body mass matrix (as mass_matrix in the shader); returns each body's world inertia.
fn mass_matrix(bodies: &[Body], dofs: &[Dof], t: &Tree, a: &mut [f32]) -> Vec<M3> {
    let nv = dofs.len();
    a.fill(0.0);
    let nb = bodies.len();
    let (mut inert, mut cmass, mut cmc, mut cio) = (Vec::with_capacity(nb), vec![0.0; nb], vec![[0.0; 3]; nb], Vec::with_capacity(nb));
    for (b, body) in bodies.iter().enumerate() {
        let m = body.com_mass[3];
        let c = add(t.xp[b], quat_rotate(t.xr[b], xyz(body.com_mass)));
        inert.push(body_inertia(body, t.xr[b]));
        cmass[b] = m;
        cmc[b] = scale(c, m);
        let cc: M3 = [scale(c, c[0]), scale(c, c[1]), scale(c, c[2])];
        let c2 = dot(c, c);
        let shift: M3 = std::array::from_fn(|col| std::array::from_fn(|row| ((if row == col { c2 } else { 0.0 }) - cc[col][row]) * m));
        cio.push(m3_add(&inert[b], &shift));
    }
    for b in (0..nb).rev() {
        if bodies[b].parent >= 0 {
            let p = bodies[b].parent as usize;
            cmass[p] += cmass[b];
            cmc[p] = add(cmc[p], cmc[b]);
            cio[p] = m3_add(&cio[p], &cio[b]);
        }
    }
    for (b, body) in bodies.iter().enumerate() {
        let i = body.dof_adr as usize;
        if body.jnt_type == JNT_FIXED || i >= nv {
            continue;
        }
        let (w, v) = motion(bodies, t, b);
        let l = add(m3_mul_v(&cio[b], w), cross(cmc[b], v));
        let p = add(scale(v, cmass[b]), cross(w, cmc[b]));
        let mut k = b as i32;
        while k >= 0 {
            let kb = &bodies[k as usize];
            let j = kb.dof_adr as usize;
            if kb.jnt_type != JNT_FIXED && j < nv {
                let (wj, vj) = motion(bodies, t, k as usize);
                let val = dot(wj, l) + dot(vj, p);
                a[i * nv + j] = val;
                a[j * nv + i] = val;
            }
            k = kb.parent;
        }
    }
    for (i, d) in dofs.iter().enumerate() {
        a[i * nv + i] += d.armature;
    }
    inert
}

fn rne(bodies: &[Body], nv: usize, opt: &Opt, t: &Tree, inert: &[M3], qd: &[f32], bias: &mut [f32]) {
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
        nbt[b] = add(add(m3_mul_v(&inert[b], wdb), cross(wb, m3_mul_v(&inert[b], wb))), cross(r, f));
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

/// The smooth dynamics of one substep from qpos, qvel (n_env, nv) under PD targets ctrl (n_env, nv).
pub fn dynamics(bodies: &[Body], dofs: &[Dof], opt: &Opt, qpos: &[f32], qvel: &[f32], ctrl: &[f32], out: Outputs) {
    let nv = dofs.len();
    let h = opt.timestep;
    let mut t = Tree::new(bodies, nv);
    let (mut a, mut x, mut bias) = (vec![0.0; nv * nv], vec![0.0; nv], vec![0.0; nv]);
    for env in 0..qpos.len() / nv {
        let (q, qd) = (&qpos[env * nv..][..nv], &qvel[env * nv..][..nv]);
        t.q.copy_from_slice(q);
        t.fk(bodies);
        let inert = mass_matrix(bodies, dofs, &t, &mut a);
        rne(bodies, nv, opt, &t, &inert, qd, &mut bias);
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
        out.qld[env * nv * nv..][..nv * nv].copy_from_slice(&a);
        chol_solve(&a, nv, &mut x);
        for i in 0..nv {
            out.qvel_smooth[env * nv + i] = qd[i] + h * x[i];
        }
    }
}
