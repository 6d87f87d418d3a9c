//! `grasp-gpu export --stage rl|bc`: writes the teacher's actor or the student as an ONNX model
//! (src/export/, docs/deploy.md). Runs on the CPU: no GPU needed.

use super::InputError;
use crate::config::Config;
use crate::eval::Select;
use crate::eval::inputs::trained;
use crate::eval::policy::load_student;
use crate::layout::task::N_OBS;
use crate::rl::{Stage, checkpoint};
use anyhow::{Context, Result};
use burn::tensor::Device;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// rl: the PPO teacher's actor (its mean action); bc: the vision student.
    #[arg(long, value_enum)]
    pub stage: Stage,
    /// Experiment name: reads logs/<NAME>_<stage> (default: ppo.experiment, "grasp").
    #[arg(short = 'e', long)]
    pub exp_name: Option<String>,
    /// The policy: our checkpoint or (--stage rl) an rsl_rl PyTorch checkpoint (.pt); its folder's
    /// config.toml applies if there is one (default: the newest in the log folder).
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// The student: the weights as Adam trained them, not their moving average.
    #[arg(long)]
    pub trained_weights: bool,
    /// The ONNX file (default: policy.onnx in the log folder).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Parent folder of the log folders.
    #[arg(long, default_value = "logs")]
    pub logs: PathBuf,
}

pub fn run(base: &Config, args: &Args) -> Result<()> {
    let select = Select {
        exp_name: args.exp_name.clone(),
        checkpoint: args.checkpoint.clone(),
        trained_weights: args.trained_weights,
        logs: args.logs.clone(),
        ..Select::default()
    };
    let (cfg, ckpt, dir) = trained(base, args.stage, &select)?;
    let out = args.output.clone().unwrap_or_else(|| dir.join("policy.onnx"));
    let folder = out.parent().filter(|p| !p.as_os_str().is_empty()).map_or(PathBuf::from("."), PathBuf::from);
    if !folder.is_dir() {
        return Err(InputError::msg(format!("--output {}: no folder {}", out.display(), folder.display())));
    }
    let dev = Device::flex();
    let meta = crate::export::metadata(&cfg, args.stage.name(), &ckpt.display().to_string());
    let bytes = match args.stage {
        Stage::Rl => {
            let actor = checkpoint::load_teacher(&ckpt, &cfg.ppo, N_OBS, 6, &dev).map_err(InputError::wrap)?.actor;
            crate::export::teacher(&actor, &meta)
        }
        Stage::Bc => {
            let cam = &cfg.render.cameras[0];
            let image = [3 * cfg.render.cameras.len(), cam.height as usize, cam.width as usize];
            let (student, _) = load_student(&ckpt, &cfg, image, args.trained_weights, &dev).map_err(InputError::wrap)?;
            crate::export::student(&student, &cfg.bc, image, &meta).map_err(InputError::wrap)?
        }
    };
    let tmp = out.with_extension("onnx.partial");
    std::fs::write(&tmp, &bytes).with_context(|| format!("cannot write {}", tmp.display())).map_err(InputError::wrap)?;
    std::fs::rename(&tmp, &out).with_context(|| format!("cannot write {}", out.display()))?;
    eprintln!("exported {} ({} stage) to {} ({} KiB)", ckpt.display(), args.stage.name(), out.display(), bytes.len() / 1024);
    Ok(())
}
