//! The engine: per-environment state on the GPU and one dispatcher per shader stage. Knows nothing of
//! grasping.

mod collide;
mod dynamics;
mod ik;
mod jacobian;
mod kinematics;
mod pipeline;
mod solve;
mod state;
pub(crate) mod tree;

pub use state::{Frame, State};

use crate::config::Config;
use crate::gpu::{Generated, Gpu};
use crate::layout::model::{FreeBox, IkOpt, Opt};
use crate::model::Model;
use anyhow::Result;
use cubecl::server::Handle;

/// The robot model on the GPU and the stages that step it. One per process is typical; states for
/// any number of environments are made from it.
pub struct Sim {
    pub gpu: &'static Gpu,
    pub model: Model,
    pub opt: Opt,
    pub ik_opt: IkOpt,
    /// Physics substeps per control step.
    pub substeps: u32,
    /// Whether `physics` finds contacts (config sim.contacts); without, ncon stays 0.
    pub contacts: bool,
    /// The box every new state starts with (config `task.box_*`).
    pub free_box: FreeBox,
    /// Read-only, shared by all environments: (n_body) Body, (nv) Dof, (n_geom) Geom (the collision
    /// geoms of bodies that move), Opt, IkOpt.
    pub(crate) bodies: Handle,
    geoms: Handle,
    dofs: Handle,
    opt_buf: Handle,
    ik_opt_buf: Handle,
    /// IkOpt with the gripper at control.gripper_closed (the scripted close and lift).
    ik_closed_buf: Handle,
    /// The stages with their entry points written for this model (src/sim/tree.rs).
    dynamics_shader: Generated,
    collide_shader: Generated,
    ik_shader: Generated,
    ik_solve_shader: Generated,
    solve_shader: Generated,
}

impl Sim {
    pub fn new(cfg: &Config) -> Result<Self> {
        Self::from_model(Model::load(cfg)?, cfg)
    }

    pub fn from_model(model: Model, cfg: &Config) -> Result<Self> {
        let gpu = Gpu::get()?;
        let opt = Opt {
            gravity: cfg.sim.gravity,
            timestep: cfg.sim.dt / cfg.sim.substeps as f32,
            friction: cfg.sim.friction,
            pad0: 0.0,
            pad1: 0.0,
            pad2: 0.0,
        };
        let finger = |b: usize| model.desc.bodies[b].joint.as_ref().map_or(u32::MAX, |_| model.bodies[b].dof_adr);
        let ik_opt = IkOpt {
            damping: cfg.ik.damping,
            action_scale: cfg.control.action_scale,
            gripper: cfg.control.gripper_open,
            max_iter: cfg.ik.max_iter,
            pos_tol: cfg.ik.pos_tol,
            rot_tol: cfg.ik.rot_tol,
            finger0: finger(model.left_finger),
            finger1: finger(model.right_finger),
            ranges: cfg.ik.ranges as u32,
        };
        let geoms = model.moving_collision_geoms();
        Ok(Self {
            gpu,
            bodies: gpu.upload(&model.bodies),
            dofs: gpu.upload(&model.dofs),
            geoms: gpu.upload(&geoms),
            opt_buf: gpu.upload(&[opt]),
            ik_opt_buf: gpu.upload(&[ik_opt]),
            ik_closed_buf: gpu.upload(&[IkOpt { gripper: cfg.control.gripper_closed, ..ik_opt }]),
            dynamics_shader: dynamics::shader(&model),
            collide_shader: collide::shader(&model, &geoms),
            ik_shader: ik::step_shader(&model),
            ik_solve_shader: ik::solve_shader(&model),
            solve_shader: solve::shader(&model),
            model,
            opt,
            ik_opt,
            substeps: cfg.sim.substeps,
            contacts: cfg.sim.contacts,
            free_box: cfg.task.free_box(),
        })
    }

    /// A state for `n_env` environments, at qpos = 0 until set; more than the device holds is bad
    /// input, refused before anything is allocated.
    pub fn state(&self, n_env: usize) -> Result<State> {
        let max = State::max_envs(self.gpu, &self.model);
        if !(1..=max).contains(&n_env) {
            let msg = format!(
                "{n_env} environments: {} holds 1 to {max} (its largest buffer binding is {} bytes)",
                self.gpu.adapter.name,
                self.gpu.max_binding_bytes()
            );
            return Err(crate::config::InputError::msg(msg));
        }
        Ok(State::new(self.gpu, &self.model, self.free_box, n_env))
    }
}

/// PD targets near `qpos`, different in every slot, so no two environments move alike: what the
/// physics benchmarks (`grasp-gpu bench physics`, `cargo bench`) step towards.
pub fn bench_targets(qpos: &[f32]) -> Vec<f32> {
    qpos.iter().enumerate().map(|(i, q)| q + 0.3 * ((i as f32) * 0.7).sin()).collect()
}
