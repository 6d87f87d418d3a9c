//! `grasp-gpu train --stage rl|bc`: trains the PPO teacher on the grasp task (rl), or distils a trained
//! teacher into the stereo-vision student (bc). Logs, TensorBoard events, checkpoints and the resolved
//! config go to logs/<experiment>_<stage>/.

use super::InputError;
use super::progress::Progress;
use crate::config::Config;
use crate::gpu::NnDevice;
use crate::rl::Stage;
use crate::rl::algorithms::Bc;
use crate::rl::algorithms::Ppo;
use crate::rl::checkpoint;
use crate::rl::distributed::{Ranks, share};
use crate::rl::env::{VecEnv, VisionEnv};
use crate::rl::runners::Distiller;
use crate::rl::runners::Runner;
use crate::rl::storage::Buffer;
use crate::task::grasp::GraspEnv;
use crate::task::stereo::StereoGrasp;
use anyhow::{Context, Result};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// rl: the PPO teacher on privileged state; bc: the vision student, distilled from the teacher.
    #[arg(long, value_enum)]
    pub stage: Stage,
    /// Parallel environments (default: ppo.num_envs of the config, 2048; bc: bc.num_envs, 1000).
    #[arg(short = 'B', long)]
    pub num_envs: Option<usize>,
    /// Training iterations (default: ppo.max_iterations, 250, or bc.max_iterations, 120); with
    /// --resume, the iteration to stop at, which must lie past the newest checkpoint's.
    #[arg(long)]
    pub max_iterations: Option<usize>,
    /// Checkpoint every N iterations (default: ppo.save_interval, 100; bc: bc.save_interval, 5).
    #[arg(long)]
    pub save_interval: Option<usize>,
    /// bc: the teacher to distil, our model_<iter>.ckpt or an rsl_rl .pt (default: the newest
    /// model_<iter>.ckpt in logs/<NAME>_rl); a config.toml beside it gives its network sizes.
    #[arg(long)]
    pub teacher: Option<PathBuf>,
    /// Seed of the environments' random streams and of the networks (default: task.seed, 1).
    #[arg(long)]
    pub seed: Option<u32>,
    /// Experiment name: logs go to logs/<NAME>_<stage> (default: ppo.experiment, "grasp").
    #[arg(short = 'e', long)]
    pub exp_name: Option<String>,
    /// Continue from the newest checkpoint in the log folder, with the configuration saved there
    /// (its config.toml; --config in its place, to change it), and the flags given now.
    #[arg(long)]
    pub resume: bool,
    /// Where the networks run: auto = the GPU, or Burn's CPU backend when the GPU is a software one.
    #[arg(long, value_enum, default_value_t = NnDevice::Auto)]
    pub nn_device: NnDevice,
    /// Parent folder of the log folders.
    #[arg(long, default_value = "logs")]
    pub logs: PathBuf,
    /// Under mpiexec (a build with `--features mpi`, docs/distributed.md): a rank that has waited
    /// this many seconds for the others in one exchange stops with an error (a rank died).
    #[arg(long, default_value_t = 600.0, value_name = "S")]
    pub rank_timeout: f64,
}

/// Trains; under mpiexec, one rank of a data-parallel run. A rank that fails ends every rank
/// (MPI_Abort), so that none waits for it.
pub fn run(cfg: &Config, from_file: bool, args: &Args) -> Result<()> {
    if !(args.rank_timeout > 0.0) {
        return Err(InputError::msg(format!("--rank-timeout must be positive, not {}", args.rank_timeout)));
    }
    let ranks = Ranks::init(args.rank_timeout).map_err(InputError::wrap)?;
    let result = base(cfg, from_file, args, &ranks).and_then(|cfg| train(&cfg, args, &ranks));
    if let (Err(e), true) = (&result, ranks.size() > 1) {
        eprintln!("error: rank {} of {}: {e:#}", ranks.rank(), ranks.size());
        ranks.abort(super::exit_code(e).into());
    }
    result
}

/// The configuration a run starts from, before its flags: `--resume` without `--config` continues
/// with the one saved in its log folder, not the build's defaults (a run started with `-c F` and
/// resumed without it would otherwise change its networks or its numbers).
fn base(cfg: &Config, from_file: bool, args: &Args, ranks: &Ranks) -> Result<Config> {
    let experiment = args.exp_name.as_ref().unwrap_or(&cfg.ppo.experiment);
    let saved = args.stage.dir(&args.logs, experiment).join("config.toml");
    if args.resume && !from_file && saved.is_file() {
        say(ranks, format!("--resume: the configuration of {}", saved.display()));
        return Config::load(&saved);
    }
    Ok(cfg.clone())
}

fn train(cfg: &Config, args: &Args, ranks: &Ranks) -> Result<()> {
    let mut cfg = cfg.clone();
    let (envs, iters, save) = match args.stage {
        Stage::Rl => (&mut cfg.ppo.num_envs, &mut cfg.ppo.max_iterations, &mut cfg.ppo.save_interval),
        Stage::Bc => (&mut cfg.bc.num_envs, &mut cfg.bc.max_iterations, &mut cfg.bc.save_interval),
    };
    for (arg, field) in [(args.num_envs, envs), (args.max_iterations, iters), (args.save_interval, save)] {
        if let Some(v) = arg {
            *field = v;
        }
    }
    if args.teacher.is_some() && args.stage == Stage::Rl {
        return Err(InputError::msg("--teacher applies to --stage bc only"));
    }
    if let Some(s) = args.seed {
        cfg.task.seed = s;
    }
    if let Some(e) = &args.exp_name {
        cfg.ppo.experiment = e.clone();
    }
    cfg.check().map_err(InputError::wrap)?; // the overrides face the same checks as a file
    let dir = args.stage.dir(&args.logs, &cfg.ppo.experiment);
    let saved = cfg.clone(); // the run's configuration, every rank's together
    // each rank: its share of the environments, its own random streams (seed + rank)
    let envs = match args.stage {
        Stage::Rl => &mut cfg.ppo.num_envs,
        Stage::Bc => &mut cfg.bc.num_envs,
    };
    *envs = share(*envs, ranks).map_err(InputError::wrap)?;
    cfg.task.seed += ranks.rank() as u32;
    if ranks.size() > 1 {
        crate::gpu::use_slot(ranks.local_rank()); // one GPU each where the machine has several
    }
    if let Some((newest, path)) = checkpoint::list(&dir, args.stage.checkpoints()).pop() {
        if !args.resume {
            return Err(InputError::msg(format!(
                "{} already holds checkpoints (newest {}): pass --resume to continue it, or -e NAME for a new run",
                dir.display(),
                path.display()
            )));
        }
        // A resumed run trains up to its configuration's max_iterations unless --max-iterations
        // says otherwise: say so before anything is written, rather than start a run with no
        // iteration left.
        let until = match args.stage {
            Stage::Rl => cfg.ppo.max_iterations,
            Stage::Bc => cfg.bc.max_iterations,
        };
        if newest >= until {
            return Err(InputError::msg(format!(
                "--resume: {} already reached iteration {newest}, and max_iterations is {until}: pass --max-iterations above {newest} to train further",
                dir.display()
            )));
        }
    }
    if args.stage == Stage::Bc {
        return distill(cfg, &saved, args, dir, ranks);
    }

    let env = GraspEnv::new(&cfg, cfg.ppo.num_envs)?;
    let gpu = env.sim.gpu;
    let (nn, on_cpu) = args.nn_device.pick(gpu);
    nn.seed(cfg.task.seed as u64);
    let (num_obs, num_actions) = (env.obs_groups()[0].1, env.num_actions());
    let mut ppo = Ppo::new(&cfg.ppo, num_obs, num_actions, &nn, cfg.task.seed as u64);
    ppo.ranks = ranks.clone();
    let mut runner = Runner::new(env, ppo, dir.clone(), gpu.device.clone())?;
    if args.resume {
        match runner.resume().map_err(InputError::wrap)? {
            Some(p) => {
                say(ranks, format!("resuming from {} (iteration {}, learning rate {:.2e})", p.display(), runner.iteration, runner.ppo.lr))
            }
            None => say(ranks, format!("--resume: no checkpoint in {}, starting afresh", dir.display())),
        }
    }
    runner.ppo.model = ranks.broadcast_module(runner.ppo.model.clone());
    write_config(&saved, &dir, ranks)?;
    say(
        ranks,
        format!(
            "training the teacher: {}, iterations {}..{}, environments on {} ({:?}), networks on {}; logs in {}",
            envs_text(saved.ppo.num_envs, ranks),
            runner.iteration,
            cfg.ppo.max_iterations,
            gpu.adapter.name,
            gpu.adapter.backend,
            if on_cpu { "the CPU (Burn flex)" } else { "the same GPU device" },
            dir.display()
        ),
    );
    on_ctrl_c(runner.stop.clone())?;
    match ranks.is_root() {
        true => runner.learn(cfg.ppo.max_iterations, Progress::new(runner.iteration, cfg.ppo.max_iterations)),
        false => runner.learn(cfg.ppo.max_iterations, |_: &str| {}),
    }
}

/// A line on stderr, from rank 0 only.
fn say(ranks: &Ranks, line: String) {
    if ranks.is_root() {
        eprintln!("{line}");
    }
}

/// "2048 envs", or "2048 envs (1024 on each of 2 ranks)".
fn envs_text(total: usize, ranks: &Ranks) -> String {
    match ranks.size() {
        1 => format!("{total} envs"),
        n => format!("{total} envs ({} on each of {n} ranks)", total / n),
    }
}

/// The run's configuration as config.toml in the log folder (rank 0).
fn write_config(cfg: &Config, dir: &std::path::Path, ranks: &Ranks) -> Result<()> {
    if ranks.is_root() {
        std::fs::write(dir.join("config.toml"), cfg.to_toml())
            .with_context(|| format!("cannot write {}", dir.join("config.toml").display()))?;
    }
    Ok(())
}

/// The first Ctrl-C sets `stop` (the loop saves and returns after its iteration), a second exits.
fn on_ctrl_c(stop: Arc<AtomicBool>) -> Result<()> {
    let seen = AtomicBool::new(false);
    ctrlc::set_handler(move || {
        if second_ctrl_c(&seen, &stop) {
            std::process::exit(130); // leave at once
        }
        eprintln!("\ninterrupt: finishing this iteration, then saving a checkpoint (Ctrl-C again to quit now)");
    })
    .context("cannot install the Ctrl-C handler")
}

/// Records a Ctrl-C in `stop`; true when it is this process's second. Counted in `seen`, not read
/// from `stop`: under mpiexec the other ranks can set `stop` (agree_stop) before the Ctrl-C the
/// launcher passes on reaches this rank, and that first one must not be taken for a second.
fn second_ctrl_c(seen: &AtomicBool, stop: &AtomicBool) -> bool {
    stop.store(true, Ordering::SeqCst);
    seen.swap(true, Ordering::SeqCst)
}

fn distill(cfg: Config, saved: &Config, args: &Args, dir: PathBuf, ranks: &Ranks) -> Result<()> {
    let (teacher_path, teacher_cfg) = checkpoint::find_teacher(&cfg, args.teacher.as_deref(), &args.logs)?;
    let b = &cfg.bc;
    let env = StereoGrasp::new(&cfg, b.num_envs).map_err(InputError::wrap)?;
    let gpu = env.env.sim.gpu;
    let (nn, on_cpu) = args.nn_device.pick(gpu);
    nn.seed(cfg.task.seed as u64);
    let (num_obs, num_actions) = (env.obs_groups()[0].1, env.num_actions());
    let teacher = checkpoint::load_teacher(&teacher_path, &teacher_cfg, num_obs, num_actions, &nn).map_err(InputError::wrap)?.actor;
    // The buffer is allocated whole: refuse one the networks' device cannot hold before trying.
    // On the CPU the whole buffer must fit the memory left; on a GPU its images tensor one buffer.
    let (whole, images) = Buffer::size(b.buffer_steps * b.num_envs, env.image_shape(), &nn);
    let (need, room, what) = if on_cpu {
        (whole, crate::host::available_bytes().unwrap_or(u64::MAX), "the memory this machine has available")
    } else {
        (images, gpu.limits.max_buffer_size, "this GPU's largest buffer")
    };
    if need > room {
        let gib = |x: u64| x as f64 / (1u64 << 30) as f64;
        let msg = format!(
            "the experience buffer ({} samples: bc.buffer_steps x environments) needs {:.1} GiB, more than {what} ({:.1} GiB): lower bc.buffer_steps or -B",
            b.buffer_steps * b.num_envs,
            gib(whole),
            gib(room)
        );
        return Err(InputError::msg(msg));
    }
    let mut bc = Bc::new(&cfg, &nn);
    bc.ranks = ranks.clone();
    let mut d = Distiller::new(env, bc, teacher, dir.clone(), gpu.device.clone(), cfg.task.seed as u64)?;
    if args.resume {
        match d.resume().map_err(InputError::wrap)? {
            Some((p, buffer)) => say(ranks, format!("resuming from {} (iteration {}), {buffer}", p.display(), d.iteration)),
            None => say(ranks, format!("--resume: no checkpoint in {}, starting afresh", dir.display())),
        }
    }
    d.bc.model = ranks.broadcast_module(d.bc.model.clone());
    if let Some(ema) = &mut d.bc.ema {
        ema.model = ranks.broadcast_module(ema.model.clone());
    }
    write_config(saved, &dir, ranks)?;
    say(
        ranks,
        format!(
            "distilling {} into the student: {} x {} steps per iteration, iterations {}..{}, buffer {} samples ({:.0} MiB){}; environments on {} ({:?}), networks on {}; logs in {}",
            teacher_path.display(),
            envs_text(saved.bc.num_envs, ranks),
            b.steps_per_env,
            d.iteration,
            b.max_iterations,
            b.buffer_steps * b.num_envs,
            d.buffer_bytes() as f64 / (1 << 20) as f64,
            if ranks.size() > 1 { " a rank" } else { "" },
            gpu.adapter.name,
            gpu.adapter.backend,
            if on_cpu { "the CPU (Burn flex)" } else { "the same GPU device" },
            dir.display()
        ),
    );
    on_ctrl_c(d.stop.clone())?;
    match ranks.is_root() {
        true => d.learn(b.max_iterations, Progress::new(d.iteration, b.max_iterations)),
        false => d.learn(b.max_iterations, |_: &str| {}),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ctrl_c_after_the_other_ranks_agreed_to_stop_is_the_first_and_the_next_is_the_second() {
        let (seen, stop) = (AtomicBool::new(false), AtomicBool::new(true));
        assert!(!second_ctrl_c(&seen, &stop), "the stop was agreed, but this process saw no Ctrl-C yet");
        assert!(second_ctrl_c(&seen, &stop));
        let (seen, stop) = (AtomicBool::new(false), AtomicBool::new(false));
        assert!(!second_ctrl_c(&seen, &stop) && stop.load(Ordering::SeqCst), "the first sets stop");
    }
}
