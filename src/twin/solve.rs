//! Twin of shaders/solve.wgsl: joint limits and contacts solved together, warm-started from the last
//! solve's impulses, then the step. Rows are dense here; the shader skips the slots where J is zero,
//! which gives the same numbers.

use super::linalg::chol_solve;
use super::math::{Q, V3, add, cross, dot, length, quat_conj, quat_mul, quat_normalize, quat_rotate, scale, sub};
use super::tree::Tree;
use crate::layout::model::{Body, CON_BOX, Contact, Dof, FreeBox, Impulse, MAX_CON, NO_KEY, Opt};

/// Gauss-Seidel sweeps at most, each warm-started contact from its last impulse.
const ITERS: usize = 8;
const CONVERGED: f32 = 1e-5;
/// Contact normals are soft (R = A (1 - d) / d); friction and limits hard.
const IMPEDANCE: f32 = 0.9;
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

/// One constraint row over the velocity (arm qvel, then the box's linear and angular velocity).
struct Row {
    j: Vec<f32>,
    c: Vec<f32>,
    a: f32,
    r: f32,
    rhs: f32,
    lambda: f32,
    mu: f32,
    friction: bool,
}

/// The state of one environment's solve.
struct Rows<'a> {
    l: &'a [f32],
    nv: usize,
    bx: &'a FreeBox,
    box_c: V3,
    box_q: Q,
    rows: Vec<Row>,
}

impl Rows<'_> {
    fn finish(&mut self, j: Vec<f32>, friction: bool, rhs: f32, mu: f32, soft: bool) {
        let nv = self.nv;
        let mut c = j.clone();
        chol_solve(self.l, nv, &mut c[..nv]);
        let free = (self.bx.free != 0) as u32 as f32;
        let cv = scale([j[nv], j[nv + 1], j[nv + 2]], free / self.bx.mass);
        let cw = scale(inertia_solve(self.box_q, self.bx.inertia, [j[nv + 3], j[nv + 4], j[nv + 5]]), free);
        c[nv..nv + 3].copy_from_slice(&cv);
        c[nv + 3..].copy_from_slice(&cw);
        let mut a = 0.0;
        for k in 0..nv + 6 {
            a += j[k] * c[k];
        }
        let r = if soft { a * (1.0 - IMPEDANCE) / IMPEDANCE } else { 0.0 };
        self.rows.push(Row { j, c, a: a.max(1e-12) + r, r, rhs, lambda: 0.0, mu, friction });
    }

    /// add_point: sign * (velocity of point p of `who` along d) into j.
    fn add_point(&self, t: &Tree, j: &mut [f32], who: i32, p: V3, d: V3, sign: f32) {
        let nv = self.nv;
        if who == CON_BOX {
            let tq = cross(sub(p, self.box_c), d);
            for k in 0..3 {
                j[nv + k] += sign * d[k];
                j[nv + 3 + k] += sign * tq[k];
            }
        } else if who >= 0 {
            for i in 0..nv {
                j[i] += sign * dot(t.jlin[i], d);
            }
        }
    }
}

/// The impulses the last solve left on the contact with `key` (slot c first, as the shader looks).
fn last_impulse(last: &[Impulse], c: usize, key: u32) -> [f32; 3] {
    let used = last.iter().take_while(|w| w.key != NO_KEY);
    match std::iter::once(&last[c]).chain(used).find(|w| w.key == key) {
        Some(w) => [w.n, w.t1, w.t2],
        None => [0.0; 3],
    }
}

fn row_dot(r: &Row, v: &[f32]) -> f32 {
    let mut s = 0.0;
    for k in 0..v.len() {
        s += r.j[k] * v[k];
    }
    s
}

fn row_apply(r: &Row, v: &mut [f32], dl: f32) {
    for k in 0..v.len() {
        v[k] += r.c[k] * dl;
    }
}

/// One substep of every environment: qpos, qvel (n_env, nv), box_pose (n_env, 7) and box_vel
/// (n_env, 6) from qvel_smooth and qld of `dynamics` and the contacts of `collide`; impulse
/// (n_env, MAX_CON) in: the last solve's, out: this one's.
#[allow(clippy::too_many_arguments)]
pub fn solve(
    bodies: &[Body],
    dofs: &[Dof],
    opt: &Opt,
    qpos: &mut [f32],
    qvel: &mut [f32],
    qvel_smooth: &[f32],
    qld: &[f32],
    boxes: &[FreeBox],
    box_pose: &mut [f32],
    box_vel: &mut [f32],
    contacts: &[Contact],
    ncon: &[u32],
    impulse: &mut [Impulse],
) {
    let nv = dofs.len();
    let h = opt.timestep;
    let mut t = Tree::new(bodies, nv);
    for (env, bx) in boxes.iter().enumerate() {
        let q = &mut qpos[env * nv..][..nv];
        let pose = &mut box_pose[env * 7..][..7];
        let bvel = &mut box_vel[env * 6..][..6];
        let free = bx.free != 0;
        let mut v = vec![0.0f32; nv + 6];
        v[..nv].copy_from_slice(&qvel_smooth[env * nv..][..nv]);
        if free {
            for k in 0..3 {
                v[nv + k] = bvel[k] + h * opt.gravity[k];
                v[nv + 3 + k] = bvel[3 + k];
            }
        }
        let mut rows = Rows {
            l: &qld[env * nv * nv..][..nv * nv],
            nv,
            bx,
            box_c: [pose[0], pose[1], pose[2]],
            box_q: [pose[3], pose[4], pose[5], pose[6]],
            rows: Vec::new(),
        };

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
                let mut j = vec![0.0; nv + 6];
                j[i] = s;
                rows.finish(j, false, e / h * if e > 0.0 { RECOVERY } else { 1.0 }, 0.0, false);
            }
        }

        t.q.copy_from_slice(q);
        t.fk(bodies);
        let first = rows.rows.len();
        let cons = &contacts[env * MAX_CON..][..(ncon[env] as usize).min(MAX_CON)];
        for con in cons {
            let p: V3 = [con.pos[0], con.pos[1], con.pos[2]];
            let n: V3 = [con.normal[0], con.normal[1], con.normal[2]];
            let t1 = cross(n, if n[0].abs() > 0.5 { [0.0, 1.0, 0.0] } else { [1.0, 0.0, 0.0] });
            let t1 = scale(t1, 1.0 / length(t1));
            let t2 = cross(n, t1);
            if con.body_b >= 0 {
                t.jacobian(bodies, con.body_b as usize, p);
            }
            let js: Vec<Vec<f32>> = [n, t1, t2]
                .iter()
                .map(|&d| {
                    let mut j = vec![0.0; nv + 6];
                    rows.add_point(&t, &mut j, con.body_b, p, d, 1.0);
                    rows.add_point(&t, &mut j, con.body_a, p, d, -1.0);
                    j
                })
                .collect();
            let dist = con.pos[3];
            let [jn, j1, j2]: [Vec<f32>; 3] = js.try_into().expect("three directions");
            rows.finish(jn, false, if dist >= 0.0 { -dist / h } else { -RECOVERY * dist / h }, 0.0, true);
            rows.finish(j1, true, 0.0, con.normal[3], false);
            rows.finish(j2, true, 0.0, con.normal[3], false);
        }

        let rs = &mut rows.rows;
        let last = &mut impulse[env * MAX_CON..][..MAX_CON];
        for (c, con) in cons.iter().enumerate() {
            let w = last_impulse(last, c, con.key);
            for d in 0..3 {
                rs[first + 3 * c + d].lambda = w[d];
                row_apply(&rs[first + 3 * c + d], &mut v, w[d]);
            }
        }
        for _ in 0..ITERS {
            let mut change = 0f32;
            let mut r = 0;
            while r < rs.len() {
                if rs[r].friction {
                    let step = |row: &Row| row.lambda - row_dot(row, &v) / row.a;
                    let mut l = [step(&rs[r]), step(&rs[r + 1])];
                    let limit = rs[r].mu * rs[r - 1].lambda;
                    let len = (l[0] * l[0] + l[1] * l[1]).sqrt();
                    if len > limit {
                        l = l.map(|x| x * (limit / len));
                    }
                    let dl = [l[0] - rs[r].lambda, l[1] - rs[r + 1].lambda];
                    row_apply(&rs[r], &mut v, dl[0]);
                    row_apply(&rs[r + 1], &mut v, dl[1]);
                    change = change.max((dl[0].abs() * rs[r].a).max(dl[1].abs() * rs[r + 1].a));
                    rs[r].lambda = l[0];
                    rs[r + 1].lambda = l[1];
                    r += 2;
                } else {
                    let l = (rs[r].lambda - (row_dot(&rs[r], &v) - rs[r].rhs + rs[r].r * rs[r].lambda) / rs[r].a).max(0.0);
                    let dl = l - rs[r].lambda;
                    row_apply(&rs[r], &mut v, dl);
                    change = change.max(dl.abs() * rs[r].a);
                    rs[r].lambda = l;
                    r += 1;
                }
            }
            if change < CONVERGED {
                break;
            }
        }
        for (c, w) in last.iter_mut().enumerate() {
            *w = match cons.get(c) {
                Some(con) => {
                    let l = |d: usize| rs[first + 3 * c + d].lambda;
                    Impulse { key: con.key, n: l(0), t1: l(1), t2: l(2) }
                }
                None => Impulse::NONE,
            };
        }

        for i in 0..nv {
            qvel[env * nv + i] = v[i];
            q[i] += h * v[i];
        }
        if free {
            let (lin, w0): (V3, V3) = ([v[nv], v[nv + 1], v[nv + 2]], [v[nv + 3], v[nv + 4], v[nv + 5]]);
            let (c, r0) = (rows.box_c, rows.box_q);
            let momentum = inertia_mul(r0, bx.inertia, w0);
            let p = add(c, scale(lin, h));
            let dq = quat_mul([0.0, w0[0], w0[1], w0[2]], r0);
            let r = quat_normalize([0, 1, 2, 3].map(|i| r0[i] + 0.5 * h * dq[i]));
            let w = inertia_solve(r, bx.inertia, momentum);
            pose[..3].copy_from_slice(&p);
            pose[3..].copy_from_slice(&r);
            bvel[..3].copy_from_slice(&lin);
            bvel[3..].copy_from_slice(&w);
        }
    }
}
