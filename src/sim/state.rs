//! Everything that varies per environment, as GPU buffers (row = environment, f32):
//!
//! | buffer       | shape              | meaning                                        | unit       |
//! |--------------|--------------------|------------------------------------------------|------------|
//! | qpos         | (n_env, nq)        | joint positions                                | rad, m     |
//! | qvel         | (n_env, nv)        | joint velocities                               | rad/s, m/s |
//! | ctrl         | (n_env, nv)        | PD position targets                            | rad, m     |
//! | xpos         | (n_env, n_body, 3) | body origins in the world frame                | m          |
//! | xquat        | (n_env, n_body, 4) | body orientations in the world frame           | wxyz       |
//! | hand_jac     | (n_env, 6, nv)     | Jacobian of the hand origin, linear first      | m/rad      |
//! | qm           | (n_env, nv, nv)    | mass matrix incl. armature (last substep's)    | kg m^2, kg |
//! | qfrc_bias    | (n_env, nv)        | gravity + Coriolis forces (last substep's)     | N m, N     |
//! | qvel_smooth  | (n_env, nv)        | velocity after a substep without constraints   | rad/s, m/s |
//! | qld          | (n_env, nv, nv)    | Cholesky factor of M + h(D + Kv), lower         |            |
//! | contacts     | (n_env, MAX_CON)   | Contact: point, gap, normal, friction, bodies   | m          |
//! | ncon         | (n_env) u32        | valid entries of contacts                      |            |
//! | impulse      | (n_env, MAX_CON)   | Impulse: each contact's at the last solve, by key | N s     |
//! | ik_goal      | (n_env, 7)         | full IK: hand position + quaternion to reach   | m, wxyz    |
//! | ik_solution  | (n_env, nq)        | full IK: joint positions found                 | rad, m     |
//! | ik_converged | (n_env)            | full IK: 1 within tolerance, else 0            |            |
//! | box_pose     | (n_env, 7)         | the box's centre + orientation                 | m, wxyz    |
//! | box_vel      | (n_env, 6)         | its linear, then angular velocity (world)      | m/s, rad/s |
//! | boxes        | (n_env) FreeBox    | its size, mass, inertia, friction, free or not |            |

use crate::gpu::Gpu;
use crate::layout::model::{Contact, Dims, FreeBox, Impulse, MAX_CON};
use crate::model::Model;
use anyhow::Result;
use burn::tensor::Tensor;
use bytemuck::Zeroable;
use cubecl::server::Handle;

pub struct State {
    pub n_env: usize,
    pub qpos: Handle,
    pub qvel: Handle,
    pub ctrl: Handle,
    pub xpos: Handle,
    pub xquat: Handle,
    pub hand_jac: Handle,
    pub qm: Handle,
    pub qfrc_bias: Handle,
    pub qvel_smooth: Handle,
    pub qld: Handle,
    pub contacts: Handle,
    pub ncon: Handle,
    pub impulse: Handle,
    pub ik_goal: Handle,
    pub ik_solution: Handle,
    pub ik_converged: Handle,
    pub box_pose: Handle,
    pub box_vel: Handle,
    pub boxes: Handle,
    /// Launch sizes: for kinematics, and for the hand Jacobian (`body` = hand).
    pub(crate) dims: Handle,
    pub(super) dims_hand: Handle,
    n_body: usize,
}

/// A host copy of the kinematic outputs, laid out as the buffers are.
#[derive(Debug, Clone)]
pub struct Frame {
    pub qpos: Vec<f32>,
    pub qvel: Vec<f32>,
    pub xpos: Vec<f32>,
    pub xquat: Vec<f32>,
    pub hand_jacobian: Vec<f32>,
}

impl State {
    /// The most environments one state holds on `gpu`: every buffer within the device's largest
    /// binding, every dispatch within one grid dimension.
    pub(super) fn max_envs(gpu: &Gpu, model: &Model) -> usize {
        let largest = (model.nv * model.nv * 4).max(MAX_CON * std::mem::size_of::<Contact>()) as u64;
        ((gpu.max_binding_bytes() / largest) as usize)
            .min(gpu.limits.max_compute_workgroups_per_dimension as usize * crate::gpu::kernel::WORKGROUP as usize)
    }

    pub(super) fn new(gpu: &Gpu, model: &Model, free_box: FreeBox, n_env: usize) -> Self {
        let (nb, nq, nv) = (model.n_body(), model.nq, model.nv);
        let dims = Dims { n_env: n_env as u32, n_body: nb as u32, nq: nq as u32, nv: nv as u32, body: 0, pad0: 0, pad1: 0, pad2: 0 };
        let zeros = |n: usize| gpu.upload(&vec![0f32; n]);
        Self {
            n_env,
            qpos: zeros(n_env * nq),
            qvel: zeros(n_env * nv),
            ctrl: zeros(n_env * nv),
            xpos: zeros(n_env * nb * 3),
            xquat: zeros(n_env * nb * 4),
            hand_jac: zeros(n_env * 6 * nv),
            qm: zeros(n_env * nv * nv),
            qfrc_bias: zeros(n_env * nv),
            qvel_smooth: zeros(n_env * nv),
            qld: zeros(n_env * nv * nv),
            contacts: gpu.upload(&vec![Contact::zeroed(); n_env * MAX_CON]),
            ncon: gpu.upload(&vec![0u32; n_env]),
            impulse: gpu.upload(&vec![Impulse::NONE; n_env * MAX_CON]),
            ik_goal: zeros(n_env * 7),
            ik_solution: zeros(n_env * nq),
            ik_converged: zeros(n_env),
            box_pose: gpu.upload(&[0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0].repeat(n_env)),
            box_vel: zeros(n_env * 6),
            boxes: gpu.upload(&vec![free_box; n_env]),
            dims: gpu.upload(&[dims]),
            dims_hand: gpu.upload(&[Dims { body: model.hand as u32, ..dims }]),
            n_body: nb,
        }
    }

    /// Sets every environment's qpos from a host array (n_env, nq).
    pub fn set_qpos(&self, gpu: &Gpu, qpos: &[f32]) {
        gpu.write(&self.qpos, qpos);
    }

    /// Sets every environment's qvel from a host array (n_env, nv).
    pub fn set_qvel(&self, gpu: &Gpu, qvel: &[f32]) {
        gpu.write(&self.qvel, qvel);
    }

    /// Sets every environment's PD targets from a host array (n_env, nv).
    pub fn set_ctrl(&self, gpu: &Gpu, ctrl: &[f32]) {
        gpu.write(&self.ctrl, ctrl);
    }

    /// xpos as a Burn tensor (n_env, n_body, 3), sharing the buffer.
    pub fn xpos_tensor(&self, gpu: &Gpu) -> Tensor<3> {
        gpu.tensor(&self.xpos, [self.n_env, self.n_body, 3])
    }

    pub fn read(&self, gpu: &Gpu) -> Result<Frame> {
        Ok(Frame {
            qpos: gpu.read(&self.qpos)?,
            qvel: gpu.read(&self.qvel)?,
            xpos: gpu.read(&self.xpos)?,
            xquat: gpu.read(&self.xquat)?,
            hand_jacobian: gpu.read(&self.hand_jac)?,
        })
    }
}
