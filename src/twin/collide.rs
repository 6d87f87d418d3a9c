//! Twin of shaders/collide.wgsl: the contacts of every environment, same pairs, same order.

use super::math::{Q, V3, add, length, quat_conj, quat_mul, quat_rotate, scale, sub};
use super::tree::{Tree, xyz};
use crate::layout::model::{
    Body, CON_BOX, CON_GROUND, Contact, FreeBox, GEOM_BOX, GEOM_COLLIDE, GEOM_SPHERE, Geom, MAX_CON, Opt, contact_key,
};

const MARGIN: f32 = 0.002;

/// WGSL's sign: -1, 0 or 1.
fn sign(x: f32) -> f32 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

struct Found<'a> {
    out: &'a mut [Contact],
    n: usize,
}

impl Found<'_> {
    #[allow(clippy::too_many_arguments)]
    fn add(&mut self, p: V3, dist: f32, n: V3, mu: f32, a: i32, b: i32, key: u32) {
        if dist >= MARGIN || self.n >= MAX_CON {
            return;
        }
        self.out[self.n] = Contact { pos: [p[0], p[1], p[2], dist], normal: [n[0], n[1], n[2], mu], body_a: a, body_b: b, key, pad0: 0 };
        self.n += 1;
    }
}

fn corner(c: V3, r: Q, e: V3, k: usize) -> V3 {
    let s = [k & 1, (k >> 1) & 1, (k >> 2) & 1].map(|bit| bit as f32 * 2.0 - 1.0);
    add(c, quat_rotate(r, [e[0] * s[0], e[1] * s[1], e[2] * s[2]]))
}

/// point_box: (outward normal, signed distance); distance MARGIN when p is not near the box.
fn point_box(p: V3, c: V3, r: Q, e: V3) -> (V3, f32) {
    let l = quat_rotate(quat_conj(r), sub(p, c));
    let pen = [e[0] - l[0].abs(), e[1] - l[1].abs(), e[2] - l[2].abs()];
    if pen[0].min(pen[1].min(pen[2])) <= -MARGIN {
        return ([0.0, 0.0, 1.0], MARGIN);
    }
    let (mut axis, mut d) = (0, pen[0]);
    for i in 1..3 {
        if pen[i] < d {
            (axis, d) = (i, pen[i]);
        }
    }
    let mut n = [0.0; 3];
    n[axis] = sign(l[axis] + 1e-30);
    (quat_rotate(r, n), -d)
}

#[allow(clippy::too_many_arguments)]
fn sphere_box(f: &mut Found, s: V3, radius: f32, c: V3, r: Q, e: V3, mu: f32, body: i32, key: u32) {
    let l = quat_rotate(quat_conj(r), sub(s, c));
    let k = [0, 1, 2].map(|i| l[i].clamp(-e[i], e[i]));
    let d = sub(l, k);
    let len = length(d);
    if len > 0.0 {
        f.add(add(c, quat_rotate(r, k)), len - radius, quat_rotate(r, scale(d, 1.0 / len)), mu, CON_BOX, body, key);
        return;
    }
    let (n, dist) = point_box(s, c, r, e);
    f.add(add(s, scale(n, -dist)), dist - radius, n, mu, CON_BOX, body, key);
}

/// contacts (n_env, MAX_CON) and ncon (n_env) from qpos (n_env, nq) and the boxes.
#[allow(clippy::too_many_arguments)]
pub fn collide(
    bodies: &[Body],
    geoms: &[Geom],
    opt: &Opt,
    nq: usize,
    qpos: &[f32],
    boxes: &[FreeBox],
    box_pose: &[f32],
    contacts: &mut [Contact],
    ncon: &mut [u32],
) {
    let mut t = Tree::new(bodies, nq);
    for (env, bx) in boxes.iter().enumerate() {
        t.q.copy_from_slice(&qpos[env * nq..][..nq]);
        t.fk(bodies);
        let mut f = Found { out: &mut contacts[env * MAX_CON..][..MAX_CON], n: 0 };
        let pose = &box_pose[env * 7..][..7];
        let (bc, br): (V3, Q) = ([pose[0], pose[1], pose[2]], [pose[3], pose[4], pose[5], pose[6]]);
        let mu_box = bx.friction.max(opt.friction);
        let up = [0.0, 0.0, 1.0];
        if bx.free != 0 {
            for k in 0..8 {
                let p = corner(bc, br, bx.half, k);
                f.add(p, p[2], up, mu_box, CON_GROUND, CON_BOX, k as u32);
            }
        }
        let box_reach = length(bx.half) + MARGIN;
        for (g, geom) in geoms.iter().enumerate().filter(|(_, g)| g.flags & GEOM_COLLIDE != 0) {
            let (gb, b) = (geom.body as usize, geom.body as i32);
            let gc = add(t.xp[gb], quat_rotate(t.xr[gb], xyz(geom.pos)));
            let gr = quat_mul(t.xr[gb], geom.quat);
            let size = xyz(geom.size);
            let near_box = length(sub(gc, bc)) < box_reach + length(size) + size[0];
            if geom.kind == GEOM_BOX {
                if near_box {
                    for k in 0..8 {
                        let p = corner(gc, gr, size, k);
                        let (n, d) = point_box(p, bc, br, bx.half);
                        f.add(p, d, n, mu_box, CON_BOX, b, contact_key(g, k));
                    }
                    for k in 0..8 {
                        let p = corner(bc, br, bx.half, k);
                        let (n, d) = point_box(p, gc, gr, size);
                        f.add(p, d, scale(n, -1.0), mu_box, CON_BOX, b, contact_key(g, 8 + k));
                    }
                }
                if gc[2] < length(size) + MARGIN {
                    for k in 0..8 {
                        let p = corner(gc, gr, size, k);
                        f.add(p, p[2], up, opt.friction, CON_GROUND, b, contact_key(g, 16 + k));
                    }
                }
            } else {
                let radius = size[0];
                let half = if geom.kind == GEOM_SPHERE { 0.0 } else { size[1] };
                let axis = quat_rotate(gr, [0.0, 0.0, half]);
                if near_box {
                    sphere_box(&mut f, sub(gc, axis), radius, bc, br, bx.half, mu_box, b, contact_key(g, 0));
                    if half > 0.0 {
                        sphere_box(&mut f, gc, radius, bc, br, bx.half, mu_box, b, contact_key(g, 1));
                        sphere_box(&mut f, add(gc, axis), radius, bc, br, bx.half, mu_box, b, contact_key(g, 2));
                    }
                }
                let near_ground = gc[2] < half + radius + MARGIN;
                for k in (0..if half == 0.0 { 1 } else { 2 }).filter(|_| near_ground) {
                    let s = add(gc, scale(axis, if k == 1 { 1.0 } else { -1.0 }));
                    f.add(sub(s, scale(up, radius)), s[2] - radius, up, opt.friction, CON_GROUND, b, contact_key(g, 16 + k));
                }
            }
        }
        ncon[env] = f.n as u32;
    }
}
