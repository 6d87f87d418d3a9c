//! The grasp task seen through the student's cameras: `Cameras` renders the stereo views of every
//! environment (kinematics first: the step itself skips it) and reads the hand's pose from the
//! kinematics' buffers, all on the GPU; `StereoGrasp` is the task with its cameras, for distillation.

use super::grasp::GraspEnv;
use crate::config::Config;
use crate::render::{Renderer, Views};
use crate::rl::env::{Observations, Step, VecEnv, Vision, VisionEnv};
use anyhow::{Result, bail};
use burn::tensor::Tensor;

pub struct Cameras {
    renderer: Renderer,
    views: Views,
}

impl Cameras {
    /// The `render.cameras` views of every environment of `env`: the student needs exactly two.
    pub fn new(env: &GraspEnv, cfg: &Config) -> Result<Self> {
        let n = cfg.render.cameras.len();
        if n != 2 {
            bail!("the student sees a left and a right camera; render.cameras lists {n}");
        }
        let renderer = Renderer::new(&env.sim, cfg)?;
        let views = renderer.student(env.state.n_env)?;
        Ok(Self { renderer, views })
    }

    pub fn image_shape(&self) -> [usize; 3] {
        let [_, c, h, w] = self.views.shape;
        [c, h, w]
    }

    /// Renders the current state of `env` and returns what the student sees.
    pub fn vision(&self, env: &GraspEnv) -> Vision {
        let (sim, s) = (&env.sim, &env.state);
        let (n, nb, hand) = (s.n_env, sim.model.n_body(), sim.model.hand);
        sim.kinematics(s);
        self.renderer.render(s, &self.views);
        let images = Tensor::cat(self.renderer.images(&self.views), 0);
        let pos = sim.gpu.tensor::<2>(&s.xpos, [n, nb * 3]).narrow(1, 3 * hand, 3);
        let quat = sim.gpu.tensor::<2>(&s.xquat, [n, nb * 4]).narrow(1, 4 * hand, 4);
        Vision { images, hand: Tensor::cat(vec![pos, quat], 1), box_pose: sim.gpu.tensor(&s.box_pose, [n, 7]) }
    }
}

/// The grasp task with the student's cameras.
pub struct StereoGrasp {
    pub env: GraspEnv,
    pub cams: Cameras,
}

impl StereoGrasp {
    pub fn new(cfg: &Config, n_env: usize) -> Result<Self> {
        let env = GraspEnv::new(cfg, n_env)?;
        let cams = Cameras::new(&env, cfg)?;
        Ok(Self { env, cams })
    }
}

impl VecEnv for StereoGrasp {
    fn num_envs(&self) -> usize {
        self.env.num_envs()
    }

    fn num_actions(&self) -> usize {
        self.env.num_actions()
    }

    fn obs_groups(&self) -> Vec<(&'static str, usize)> {
        self.env.obs_groups()
    }

    fn reset(&mut self, spread_episodes: bool) -> Result<Observations> {
        self.env.reset(spread_episodes)
    }

    fn episode_steps(&self) -> usize {
        self.env.episode_steps()
    }

    fn step(&mut self, actions: Tensor<2>) -> Result<Step> {
        self.env.step(actions)
    }
}

impl VisionEnv for StereoGrasp {
    fn image_shape(&self) -> [usize; 3] {
        self.cams.image_shape()
    }

    fn vision(&mut self) -> Result<Vision> {
        Ok(self.cams.vision(&self.env))
    }
}
