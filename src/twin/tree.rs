//! Twin of shaders/shared/tree.wgsl: one environment's tree walk in plain f32.

use super::math::{V3, add, cross, quat_axis_angle, quat_mul, quat_normalize, quat_rotate, scale, sub};
use crate::layout::model::{Body, JNT_FIXED, JNT_HINGE, JNT_SLIDE};

/// The per-thread registers of the shaders: q in, poses and Jacobian columns out.
#[derive(Debug, Clone, Default)]
pub struct Tree {
    pub q: Vec<f32>,
    pub xp: Vec<V3>,
    pub xr: Vec<[f32; 4]>,
    pub jlin: Vec<V3>,
    pub jang: Vec<V3>,
}

pub fn xyz(v: [f32; 4]) -> V3 {
    [v[0], v[1], v[2]]
}

impl Tree {
    pub fn new(bodies: &[Body], nv: usize) -> Self {
        Self {
            q: vec![0.0; nv],
            xp: vec![[0.0; 3]; bodies.len()],
            xr: vec![[1.0, 0.0, 0.0, 0.0]; bodies.len()],
            jlin: vec![[0.0; 3]; nv],
            jang: vec![[0.0; 3]; nv],
        }
    }

    /// tree_fk
    pub fn fk(&mut self, bodies: &[Body]) {
        for (b, body) in bodies.iter().enumerate() {
            let mut p = xyz(body.pos);
            let mut r = body.quat;
            if body.parent >= 0 {
                let pa = body.parent as usize;
                p = add(self.xp[pa], quat_rotate(self.xr[pa], p));
                r = quat_mul(self.xr[pa], r);
            }
            let qj = self.q[body.qpos_adr as usize];
            if body.jnt_type == JNT_HINGE {
                r = quat_mul(r, quat_axis_angle(xyz(body.axis), qj));
            } else if body.jnt_type == JNT_SLIDE {
                p = add(p, quat_rotate(r, scale(xyz(body.axis), qj)));
            }
            self.xp[b] = p;
            self.xr[b] = quat_normalize(r);
        }
    }

    /// joint_axis
    pub fn joint_axis(&self, bodies: &[Body], b: usize) -> V3 {
        quat_rotate(self.xr[b], xyz(bodies[b].axis))
    }

    /// tree_jacobian
    pub fn jacobian(&mut self, bodies: &[Body], b: usize, point: V3) {
        self.jlin.fill([0.0; 3]);
        self.jang.fill([0.0; 3]);
        let mut k = b as i32;
        while k >= 0 {
            let body = &bodies[k as usize];
            let d = body.dof_adr as usize;
            if body.jnt_type != JNT_FIXED && d < self.jlin.len() {
                let axis = self.joint_axis(bodies, k as usize);
                if body.jnt_type == JNT_HINGE {
                    self.jlin[d] = cross(axis, sub(point, self.xp[k as usize]));
                    self.jang[d] = axis;
                } else {
                    self.jlin[d] = axis;
                }
            }
            k = body.parent;
        }
    }
}
