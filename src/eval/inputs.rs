//! Which policy an evaluation (or the viewer) runs: the log folder, its saved configuration and
//! checkpoint, resolved and checked before anything runs or is written.

use crate::config::{Config, InputError};
use crate::rl::{Stage, checkpoint, import};
use anyhow::Result;
use std::path::{Path, PathBuf};

/// What the user picked (`eval`'s and `view`'s options).
#[derive(Debug, Clone, Default)]
pub struct Select {
    /// Reads logs/<exp_name>_<stage> (default: ppo.experiment).
    pub exp_name: Option<String>,
    /// Environments at once (default: eval.num_envs).
    pub num_envs: Option<usize>,
    /// Seed of the box placements (default: the saved task.seed).
    pub seed: Option<u32>,
    /// The checkpoint (default: the newest in the log folder).
    pub checkpoint: Option<PathBuf>,
    /// The student's trained weights, not their moving average.
    pub trained_weights: bool,
    /// Parent folder of the log folders.
    pub logs: PathBuf,
}

/// The log folder's configuration and checkpoint, checked before anything runs or is written.
pub struct Inputs {
    pub cfg: Config,
    pub checkpoint: PathBuf,
    pub dir: PathBuf,
    pub n_env: usize,
    pub trained_weights: bool,
}

fn input(msg: String) -> anyhow::Error {
    InputError::msg(msg)
}

pub fn inputs(base: &Config, stage: Stage, args: &Select) -> Result<Inputs> {
    let (cfg, checkpoint, dir) = trained(base, stage, args)?;
    let (cfg, n_env) = settle(cfg, args)?;
    Ok(Inputs { cfg, checkpoint, dir, n_env, trained_weights: args.trained_weights })
}

/// The configuration training saved, the checkpoint and the log folder that `args` pick (eval,
/// view, export).
pub fn trained(base: &Config, stage: Stage, args: &Select) -> Result<(Config, PathBuf, PathBuf)> {
    let exp = args.exp_name.clone().unwrap_or_else(|| base.ppo.experiment.clone());
    let dir = stage.dir(&args.logs, &exp);
    let (ckpt, saved) = match &args.checkpoint {
        Some(f) => {
            if !f.is_file() {
                return Err(input(format!("checkpoint {} not found", f.display())));
            }
            if stage == Stage::Bc && import::is_pytorch(f) {
                return Err(input(format!(
                    "{}: a PyTorch checkpoint holds a teacher; --stage bc evaluates a student (checkpoint_<iter>.ckpt)",
                    f.display()
                )));
            }
            (f.clone(), f.parent().unwrap_or(Path::new(".")).join("config.toml"))
        }
        None => {
            if !dir.is_dir() {
                return Err(input(format!(
                    "no log folder {}: train first (grasp-gpu train --stage {}) or pass --checkpoint FILE",
                    dir.display(),
                    stage.name()
                )));
            }
            let saved = dir.join("config.toml");
            if !saved.is_file() {
                return Err(input(format!("{} has no saved config.toml: evaluation runs the configuration training saved", dir.display())));
            }
            let prefix = stage.checkpoints();
            let Some((_, newest)) = checkpoint::list(&dir, prefix).pop() else {
                return Err(input(format!("no checkpoint ({prefix}_<iter>.ckpt) in {}", dir.display())));
            };
            (newest, saved)
        }
    };
    let cfg = if saved.is_file() {
        Config::load(&saved)?
    } else if import::is_pytorch(&ckpt) {
        base.clone()
    } else {
        return Err(input(format!("no saved config.toml beside {}: evaluation runs the configuration training saved", ckpt.display())));
    };
    if args.trained_weights && stage != Stage::Bc {
        return Err(input("--trained-weights picks a student's weights (--stage bc)".into()));
    }
    Ok((cfg, ckpt, dir))
}

/// What evaluation changes in a configuration: the box free, no episode ended by a knock (the
/// failure rule judges it), `--seed`; and the environments (`-B`, default eval.num_envs).
pub fn settle(mut cfg: Config, args: &Select) -> Result<(Config, usize)> {
    cfg.task.box_free = true;
    cfg.task.knock_m = 0.0;
    if let Some(s) = args.seed {
        cfg.task.seed = s;
    }
    let n_env = args.num_envs.unwrap_or(cfg.eval.num_envs);
    if n_env == 0 {
        return Err(input("-B/--num-envs must be at least 1".into()));
    }
    Ok((cfg, n_env))
}
