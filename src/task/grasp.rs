//! The grasp task (docs/recipe.md): bring the open gripper to a graspable pose over a randomly placed box.
//! One step: action IK -> physics substeps -> grasp_task.wgsl (reward, done, resets, observations).
//! The IK and the task compute the poses they need themselves, so the step skips the kinematics
//! stage: `sim.forward` refreshes xpos/xquat for whoever draws the scene. No host copy: actions, observations, rewards and flags are Burn
//! tensors over the GPU buffers.
//!
//! | buffer    | shape        | meaning                                               | unit    |
//! |-----------|--------------|-------------------------------------------------------|---------|
//! | episode   | (n) Episode  | steps since reset, resets so far, reward sum          |         |
//! | obs       | (n, 14)      | finger - box pos, finger quat, box pos, box quat      | m, wxyz |
//! | reward    | (n)          | exp(-keypoint distance) * scale * dt, before resets   |         |
//! | done      | (n)          | 1.0 where the episode ended this step                 |         |
//! | time_out  | (n)          | 1.0 where it ended by the time limit                  |         |
//! | final_sum | (n)          | the ended episode's reward sum, else 0                |         |
//! | final_len | (n)          | the ended episode's length, else 0                    | steps   |
//! | nonfinite | (1) u32      | environments reset for non-finite state, in total     |         |

use crate::config::Config;
use crate::gpu::Generated;
use crate::layout::task::{Episode, MODE_RESET, MODE_RESET_SPREAD, MODE_STEP, N_OBS, TaskOpt};
use crate::model::Model;
use crate::rl::env::{Observations, Step, VecEnv};
use crate::sim::tree::{self, wgsl};
use crate::sim::{Sim, State};
use anyhow::{Result, bail};
use burn::tensor::Tensor;
use cubecl::server::Handle;

pub struct GraspEnv {
    pub sim: Sim,
    pub state: State,
    pub opt: TaskOpt,
    episode_length_s: f32,
    /// TaskOpt for MODE_STEP, MODE_RESET, MODE_RESET_SPREAD.
    opts: [Handle; 3],
    /// grasp_task.wgsl with its entry point written for the model.
    shader: Generated,
    home: Handle,
    pub episode: Handle,
    pub obs: Handle,
    pub reward: Handle,
    pub done: Handle,
    pub time_out: Handle,
    pub final_sum: Handle,
    pub final_len: Handle,
    nonfinite: Handle,
}

impl GraspEnv {
    pub fn new(cfg: &Config, n_env: usize) -> Result<Self> {
        if n_env == 0 {
            bail!("the number of environments must be at least 1");
        }
        let sim = Sim::new(cfg)?;
        let m = &sim.model;
        let t = &cfg.task;
        let opt = TaskOpt {
            box_lo: [t.box_x[0], t.box_y[0], t.box_z, t.box_yaw[0]],
            box_hi: [t.box_x[1], t.box_y[1], t.box_z, t.box_yaw[1]],
            seed: t.seed,
            max_len: t.max_len(cfg.sim.dt),
            mode: MODE_STEP,
            left: m.left_finger as u32,
            right: m.right_finger as u32,
            dt: cfg.sim.dt,
            reward_scale: t.reward_scale,
            keypoint: t.keypoint_offset,
            tip_offset: t.tip_offset,
            knock_m: if t.box_free { t.knock_m } else { 0.0 },
            knock_cos: t.knock_deg.to_radians().cos(),
            pad0: 0,
        };
        let gpu = sim.gpu;
        let zeros = |len: usize| gpu.upload(&vec![0f32; len]);
        let state = sim.state(n_env)?;
        Ok(Self {
            opts: [MODE_STEP, MODE_RESET, MODE_RESET_SPREAD].map(|mode| gpu.upload(&[TaskOpt { mode, ..opt }])),
            shader: shader(m),
            home: gpu.upload(&cfg.control.default_qpos),
            episode: gpu.upload(&vec![Episode::default(); n_env]),
            obs: zeros(n_env * N_OBS),
            reward: zeros(n_env),
            done: zeros(n_env),
            time_out: zeros(n_env),
            final_sum: zeros(n_env),
            final_len: zeros(n_env),
            nonfinite: gpu.upload(&[0u32]),
            episode_length_s: t.episode_length_s,
            opt,
            state,
            sim,
        })
    }

    /// The task stage alone (grasp_task.wgsl) in `mode` (MODE_STEP after physics, or a reset).
    pub fn task(&self, mode: u32) {
        let s = &self.state;
        self.sim.gpu.launch_generated(
            &self.shader,
            s.n_env as u32,
            &[
                &s.dims,
                &self.sim.bodies,
                &self.opts[mode as usize],
                &self.home,
                &s.qpos,
                &s.qvel,
                &s.ctrl,
                &s.box_pose,
                &self.episode,
                &self.obs,
                &self.reward,
                &self.done,
                &self.time_out,
                &self.final_sum,
                &self.final_len,
                &self.nonfinite,
                &s.box_vel,
            ],
        );
    }

    /// Resets every environment (counters at 0, or spread over [0, episode length)).
    pub fn reset_all(&self, spread_episodes: bool) {
        self.task(if spread_episodes { MODE_RESET_SPREAD } else { MODE_RESET });
    }

    /// One control step with the actions in `action` (n_env, 6).
    pub fn step_with(&self, action: &Handle) {
        self.sim.ik_step(&self.state, action);
        self.sim.physics(&self.state);
        self.task(MODE_STEP);
    }

    /// Environments reset so far because their state was not finite.
    pub fn nonfinite_count(&self) -> Result<u32> {
        Ok(self.sim.gpu.read::<u32>(&self.nonfinite)?[0])
    }

    fn observations(&self) -> Observations {
        Observations(vec![("policy", self.sim.gpu.tensor(&self.obs, [self.state.n_env, N_OBS]))])
    }

    fn flat(&self, h: &Handle) -> Tensor<1> {
        self.sim.gpu.tensor(h, [self.state.n_env])
    }
}

/// The teacher's observations (n, 14) of the same state with the box at `box_pose` (n, 7): the
/// fingers' position (finger - box, plus box) and orientation are kept, the rest follows the box.
pub fn with_box(obs: Tensor<2>, box_pose: Tensor<2>) -> Tensor<2> {
    let fingers = obs.clone().narrow(1, 0, 3) + obs.clone().narrow(1, 7, 3);
    Tensor::cat(vec![fingers - box_pose.clone().narrow(1, 0, 3), obs.narrow(1, 3, 4), box_pose], 1)
}

/// shaders/grasp_task.wgsl completed with its entry point for `model`: the fingers' poses at qpos,
/// `advance`, and `observe` with the fingers' poses at the joint positions after it (home where the
/// environment reset).
fn shader(model: &Model) -> Generated {
    let (l, r) = (model.left_finger, model.right_finger);
    let fingers = format!("Fingers(0.5 * (xp{l} + xp{r}), xr{l})");
    tree::stage("grasp_task", model, |o| {
        wgsl!(o, "{{");
        tree::fk(o, model);
        wgsl!(o, "let f = {fingers};\n    if !advance(env, f) {{\n        observe(env, f);\n        return;\n    }}\n    }}");
        for i in 0..model.nq {
            wgsl!(o, "q{i} = home[{i}];");
        }
        tree::fk(o, model);
        wgsl!(o, "observe(env, {fingers});");
    })
}

impl VecEnv for GraspEnv {
    fn num_envs(&self) -> usize {
        self.state.n_env
    }

    fn num_actions(&self) -> usize {
        6
    }

    fn obs_groups(&self) -> Vec<(&'static str, usize)> {
        vec![("policy", N_OBS)]
    }

    fn reset(&mut self, spread_episodes: bool) -> Result<Observations> {
        self.reset_all(spread_episodes);
        Ok(self.observations())
    }

    fn episode_steps(&self) -> usize {
        self.opt.max_len as usize
    }

    fn step(&mut self, actions: Tensor<2>) -> Result<Step> {
        let [n, a] = actions.dims();
        if (n, a) != (self.num_envs(), self.num_actions()) {
            bail!("actions of shape [{n}, {a}], expected [{}, {}]", self.num_envs(), self.num_actions());
        }
        let handle = self.sim.gpu.handle(actions);
        self.step_with(&handle);
        let (done, time_out) = (self.flat(&self.done), self.flat(&self.time_out));
        let mut episode_sums = vec![("rew_keypoints", self.flat(&self.final_sum) / self.episode_length_s)];
        if self.opt.knock_m > 0.0 {
            // the share of episodes that ended early: a knocked box (or a non-finite state)
            episode_sums.push(("knocked", done.clone() - time_out.clone()));
        }
        Ok(Step {
            obs: self.observations(),
            reward: self.flat(&self.reward),
            done,
            time_out,
            episode_length: self.flat(&self.final_len),
            episode_return: self.flat(&self.final_sum),
            episode_sums,
        })
    }
}
