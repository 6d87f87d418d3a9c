//! Twin of `Sim::physics` (src/sim/pipeline.rs): the substeps of the three physics stages, with the
//! state of every environment on the host.

use super::{collide, dynamics, solve};
use crate::layout::model::{Contact, FreeBox, Geom, Impulse, MAX_CON, Opt};
use crate::model::Model;
use bytemuck::Zeroable;

/// Host copies of the buffers the physics stages read and write, laid out as on the GPU.
pub struct Physics {
    pub qpos: Vec<f32>,
    pub qvel: Vec<f32>,
    pub ctrl: Vec<f32>,
    pub boxes: Vec<FreeBox>,
    pub box_pose: Vec<f32>,
    pub box_vel: Vec<f32>,
    pub qm: Vec<f32>,
    pub qfrc_bias: Vec<f32>,
    pub qvel_smooth: Vec<f32>,
    pub qld: Vec<f32>,
    pub contacts: Vec<Contact>,
    pub ncon: Vec<u32>,
    pub impulse: Vec<Impulse>,
}

impl Physics {
    /// `n` environments at qpos = qvel = 0, boxes `b` at the origin, unrotated.
    pub fn new(model: &Model, b: FreeBox, n: usize) -> Self {
        let nv = model.nv;
        Self {
            qpos: vec![0.0; n * nv],
            qvel: vec![0.0; n * nv],
            ctrl: vec![0.0; n * nv],
            boxes: vec![b; n],
            box_pose: [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0].repeat(n),
            box_vel: vec![0.0; n * 6],
            qm: vec![0.0; n * nv * nv],
            qfrc_bias: vec![0.0; n * nv],
            qvel_smooth: vec![0.0; n * nv],
            qld: vec![0.0; n * nv * nv],
            contacts: vec![Contact::zeroed(); n * MAX_CON],
            ncon: vec![0; n],
            impulse: vec![Impulse::NONE; n * MAX_CON],
        }
    }

    /// One substep: dynamics, collide (when `contacts`, as `Sim::contacts`; without, ncon stays as it
    /// is), solve.
    pub fn substep(&mut self, model: &Model, geoms: &[Geom], opt: &Opt, contacts: bool) {
        let out =
            dynamics::Outputs { qm: &mut self.qm, qfrc_bias: &mut self.qfrc_bias, qvel_smooth: &mut self.qvel_smooth, qld: &mut self.qld };
        dynamics::dynamics(&model.bodies, &model.dofs, opt, &self.qpos, &self.qvel, &self.ctrl, out);
        if contacts {
            collide::collide(
                &model.bodies,
                geoms,
                opt,
                model.nq,
                &self.qpos,
                &self.boxes,
                &self.box_pose,
                &mut self.contacts,
                &mut self.ncon,
            );
        }
        solve::solve(
            &model.bodies,
            &model.dofs,
            opt,
            &mut self.qpos,
            &mut self.qvel,
            &self.qvel_smooth,
            &self.qld,
            &self.boxes,
            &mut self.box_pose,
            &mut self.box_vel,
            &self.contacts,
            &self.ncon,
            &mut self.impulse,
        );
    }
}
