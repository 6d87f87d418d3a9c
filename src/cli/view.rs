//! `grasp-gpu view [--policy none|rl|bc]`: the scene in the viewer without evaluating. Episodes run
//! on and reset as in training, driven by no policy (zero actions), the
//! teacher, or the student; `c` switches to what the student's cameras see.

use super::InputError;
use super::eval::{Pace, Source};
use crate::config::Config;
use crate::eval::{Inputs, Policy, inputs, settle};
use crate::rl::Stage;
use crate::rl::env::VecEnv;
use crate::task::grasp::GraspEnv;
use crate::viewer::Show;
use anyhow::Result;
use burn::tensor::{Device, Tensor};

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq)]
pub enum Driver {
    /// Zero actions.
    None,
    /// The PPO teacher (its newest checkpoint, or --checkpoint).
    Rl,
    /// The vision student.
    Bc,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// What moves the arm.
    #[arg(long, value_enum, default_value_t = Driver::None)]
    pub policy: Driver,
    #[command(flatten)]
    pub source: Source,
    #[command(flatten)]
    pub pace: Pace,
}

struct Live {
    name: &'static str,
    env: GraspEnv,
    policy: Option<Policy>,
    nn: Device,
    obs: Tensor<2>,
    steps: u64,
}

impl Show for Live {
    fn env(&self) -> &GraspEnv {
        &self.env
    }

    fn step(&mut self) -> Result<()> {
        let dev = &self.env.sim.gpu.device;
        let action = match &mut self.policy {
            Some(p) => p.act(&self.env, self.obs.clone(), &self.nn).0.to_device(dev),
            None => Tensor::zeros([self.env.num_envs(), self.env.num_actions()], dev),
        };
        self.obs = self.env.step(action)?.obs.policy()?;
        self.steps += 1;
        Ok(())
    }

    fn done(&self) -> bool {
        false
    }

    fn restart(&mut self) -> Result<bool> {
        self.obs = self.env.reset(false)?.policy()?;
        Ok(true)
    }

    fn status(&self) -> Result<String> {
        Ok(format!("grasp-gpu view {} | step {}", self.name, self.steps))
    }
}

pub fn run(base: &Config, args: &Args) -> Result<()> {
    let stage = match args.policy {
        Driver::None => None,
        Driver::Rl => Some(Stage::Rl),
        Driver::Bc => Some(Stage::Bc),
    };
    let inp = match stage {
        Some(stage) => inputs(base, stage, &args.source.select())?,
        None => {
            let (cfg, n_env) = settle(base.clone(), &args.source.select())?;
            Inputs { cfg, checkpoint: Default::default(), dir: std::path::PathBuf::from("."), n_env, trained_weights: false }
        }
    };
    let el = crate::viewer::display().map_err(|why| InputError::msg(format!("{why}: view needs a window")))?;
    let mut env = GraspEnv::new(&inp.cfg, inp.n_env)?;
    let (nn, _) = args.source.nn_device.pick(env.sim.gpu);
    let policy = match stage {
        Some(stage) => Some(Policy::load(&inp, stage, &env, &nn).map_err(InputError::wrap)?),
        None => None,
    };
    let obs = env.reset(false)?.policy()?;
    let name = stage.map_or("none", |s| s.name());
    let mut live = Live { name, env, policy, nn, obs, steps: 0 };
    let shown = crate::viewer::run(el, &mut live, &inp.cfg, crate::viewer::Options { speed: args.pace.speed, shots: inp.dir.clone() })?;
    eprintln!("{}", shown.describe(inp.cfg.sim.dt));
    Ok(())
}
