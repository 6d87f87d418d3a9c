//! `grasp-gpu train --stage rl`: trains the PPO teacher on the grasp task. Logs, TensorBoard events,
//! checkpoints and the resolved config go to logs/<experiment>_rl/.

use super::InputError;
use crate::config::Config;
use crate::rl::checkpoint;
use crate::rl::env::VecEnv;
use crate::rl::ppo::Ppo;
use crate::rl::runner::Runner;
use crate::task::grasp::GraspEnv;
use anyhow::{Context, Result, bail};
use std::path::PathBuf;
use std::sync::atomic::Ordering;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// rl: the PPO teacher on privileged state; bc: the vision student (not built yet).
    #[arg(long, value_enum)]
    pub stage: Stage,
    /// Parallel environments (default: ppo.num_envs of the config, 2048).
    #[arg(short = 'B', long)]
    pub num_envs: Option<usize>,
    /// Training iterations (default: ppo.max_iterations, 300).
    #[arg(long)]
    pub max_iterations: Option<usize>,
    /// Seed of the environments' random streams and of the networks (default: task.seed, 1).
    #[arg(long)]
    pub seed: Option<u32>,
    /// Experiment name: logs go to logs/<NAME>_rl (default: ppo.experiment, "grasp").
    #[arg(short = 'e', long)]
    pub exp_name: Option<String>,
    /// Continue from the newest checkpoint in the log folder.
    #[arg(long)]
    pub resume: bool,
    /// Where the networks run: auto = the GPU, or Burn's CPU backend when the GPU is a software one.
    #[arg(long, value_enum, default_value_t = NnDevice::Auto)]
    pub nn_device: NnDevice,
    /// Parent folder of the log folders.
    #[arg(long, default_value = "logs")]
    pub logs: PathBuf,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq)]
pub enum Stage {
    Rl,
    Bc,
}

impl Stage {
    /// The log folder's suffix: logs/<experiment>_<stage>.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Rl => "rl",
            Stage::Bc => "bc",
        }
    }
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq)]
pub enum NnDevice {
    Auto,
    Gpu,
    Cpu,
}

impl NnDevice {
    /// The networks' device, and whether it is Burn's CPU backend (auto: when the GPU is a software
    /// one, where Burn's CPU backend runs these small networks faster).
    pub fn pick(self, gpu: &crate::gpu::Gpu) -> (burn::tensor::Device, bool) {
        let on_cpu = match self {
            NnDevice::Auto => gpu.adapter.device_type == burn::backend::wgpu::wgpu::DeviceType::Cpu,
            NnDevice::Gpu => false,
            NnDevice::Cpu => true,
        };
        (if on_cpu { burn::tensor::Device::flex() } else { gpu.device.clone() }, on_cpu)
    }
}

pub fn run(cfg: &Config, args: &Args) -> Result<()> {
    if args.stage == Stage::Bc {
        bail!("`train --stage bc` (the vision student) is not built yet; `train --stage rl` trains the teacher");
    }
    let mut cfg = cfg.clone();
    if let Some(n) = args.num_envs {
        cfg.ppo.num_envs = n;
    }
    if let Some(n) = args.max_iterations {
        cfg.ppo.max_iterations = n;
    }
    if let Some(s) = args.seed {
        cfg.task.seed = s;
    }
    if let Some(e) = &args.exp_name {
        cfg.ppo.experiment = e.clone();
    }
    cfg.check().map_err(InputError::wrap)?; // the overrides face the same checks as a file
    let dir = args.logs.join(format!("{}_{}", cfg.ppo.experiment, args.stage.name()));
    let existing = checkpoint::list(&dir);
    if !existing.is_empty() && !args.resume {
        return Err(InputError::wrap(anyhow::anyhow!(
            "{} already holds checkpoints (newest {}): pass --resume to continue it, or -e NAME for a new run",
            dir.display(),
            existing.last().unwrap().1.display()
        )));
    }

    let env = GraspEnv::new(&cfg, cfg.ppo.num_envs)?;
    let gpu = env.sim.gpu;
    let (nn, on_cpu) = args.nn_device.pick(gpu);
    nn.seed(cfg.task.seed as u64);
    let (num_obs, num_actions) = (env.obs_groups()[0].1, env.num_actions());
    let ppo = Ppo::new(&cfg.ppo, num_obs, num_actions, &nn, cfg.task.seed as u64);
    let mut runner = Runner::new(env, ppo, dir.clone(), gpu.device.clone())?;
    if args.resume {
        match runner.resume().map_err(InputError::wrap)? {
            Some(p) => eprintln!("resuming from {} (iteration {}, learning rate {:.2e})", p.display(), runner.iteration, runner.ppo.lr),
            None => eprintln!("--resume: no checkpoint in {}, starting afresh", dir.display()),
        }
    }
    std::fs::write(dir.join("config.toml"), cfg.to_toml()).with_context(|| format!("cannot write {}", dir.join("config.toml").display()))?;
    eprintln!(
        "training the teacher: {} envs, iterations {}..{}, environments on {} ({:?}), networks on {}; logs in {}",
        cfg.ppo.num_envs,
        runner.iteration,
        cfg.ppo.max_iterations,
        gpu.adapter.name,
        gpu.adapter.backend,
        if on_cpu { "the CPU (Burn flex)" } else { "the same GPU device" },
        dir.display()
    );
    let stop = runner.stop.clone();
    ctrlc::set_handler(move || {
        if stop.swap(true, Ordering::SeqCst) {
            std::process::exit(130); // a second Ctrl-C: leave at once
        }
        eprintln!("\ninterrupt: finishing this iteration, then saving a checkpoint (Ctrl-C again to quit now)");
    })
    .context("cannot install the Ctrl-C handler")?;
    runner.learn(cfg.ppo.max_iterations, |line| println!("{line}"))
}
