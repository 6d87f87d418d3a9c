//! `grasp-gpu soak [--envs 2048] [--steps 1000] [--action-scale 1] [--free-box] [--seed S] [--json]`:
//! the grasp task under uniform random actions in [-S, S] (S up to 100x the policy's range drives the
//! arm into its limits, the ground and the box). Counts the environments the task reset for
//! non-finite state, and the non-finite values that reached an observation or a reward (must be 0:
//! the run fails otherwise). Resident memory and the GPU memory reserved, after the first steps,
//! halfway and at the end, tell growth from a one-time rise. `--json` prints one object: envs, steps,
//! env_steps, action_scale, box_free, seconds, env_steps_per_s, nonfinite_resets, nonfinite_values,
//! rss_start_mib, rss_mid_mib, rss_end_mib, gpu_start_mib, gpu_end_mib, adapter (a public contract:
//! extend only).

use crate::config::{Config, InputError};
use crate::rl::env::VecEnv;
use crate::task::grasp::GraspEnv;
use anyhow::{Result, bail};
use burn::tensor::{Distribution, Int, Tensor};
use serde_json::json;
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Parallel environments.
    #[arg(long, default_value_t = 2048)]
    pub envs: usize,
    /// Control steps of every environment.
    #[arg(long, default_value_t = 1000)]
    pub steps: usize,
    /// Actions are uniform in [-S, S] (the policy's range is about [-1, 1]).
    #[arg(long, default_value_t = 1.0)]
    pub action_scale: f32,
    /// The box as a free body (evaluation's set-up) instead of fixed (training's).
    #[arg(long)]
    pub free_box: bool,
    /// Seed of the resets and of the actions (default: task.seed).
    #[arg(long)]
    pub seed: Option<u32>,
    /// One JSON object on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Values of `x` that are NaN or infinite, as a one-element count on x's device.
pub fn nonfinite<const D: usize>(x: Tensor<D>) -> Tensor<1, Int> {
    x.is_finite().bool_not().int().sum()
}

pub fn run(base: &Config, args: &Args) -> Result<()> {
    let s = args.action_scale;
    if args.envs == 0 || args.steps == 0 || !(s.is_finite() && s > 0.0) {
        return Err(InputError::msg(format!("--envs and --steps must be at least 1, --action-scale finite and > 0 (got {s})")));
    }
    let mut cfg = base.clone();
    cfg.task.box_free = args.free_box;
    if let Some(seed) = args.seed {
        cfg.task.seed = seed;
    }
    let mut env = GraspEnv::new(&cfg, args.envs)?;
    let device = env.sim.gpu.device.clone();
    device.seed(cfg.task.seed as u64);
    let obs = env.reset(true)?;
    let mut leaks = nonfinite(obs.policy()?);
    let bar = super::progress::steps(args.steps, "soak");
    let warm = args.steps.min(10);
    let gpu_mib = || env.sim.gpu.memory_reserved() as f64 / (1u64 << 20) as f64;
    let (t0, mut rss_start, mut rss_mid, mut gpu_start) = (Instant::now(), None, None, 0.0);
    for k in 1..=args.steps {
        let step = env.step(Tensor::<2>::random([args.envs, 6], Distribution::Uniform(-s as f64, s as f64), &device))?;
        leaks = leaks + nonfinite(step.obs.policy()?) + nonfinite(step.reward);
        if k == warm {
            env.sim.gpu.sync()?;
            (rss_start, gpu_start) = (crate::host::resident_mib(), gpu_mib());
        }
        if k == args.steps / 2 {
            rss_mid = crate::host::resident_mib();
        }
        bar.set_position(k as u64);
        if bar.is_hidden() && k % (args.steps / 10).max(1) == 0 && !args.json {
            eprintln!("soak: {k}/{} steps, {:.1} s", args.steps, t0.elapsed().as_secs_f64());
        }
    }
    let leaks = leaks.into_scalar::<i64>();
    let seconds = t0.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let (env_steps, resets, rss_end, gpu_end) = (args.envs * args.steps, env.nonfinite_count()?, crate::host::resident_mib(), gpu_mib());
    let adapter = &env.sim.gpu.adapter;
    if args.json {
        let doc = json!({
            "bench": "soak", "envs": args.envs, "steps": args.steps, "env_steps": env_steps, "action_scale": s,
            "box_free": args.free_box, "seconds": seconds, "env_steps_per_s": env_steps as f64 / seconds,
            "nonfinite_resets": resets, "nonfinite_values": leaks, "rss_start_mib": rss_start, "rss_mid_mib": rss_mid, "rss_end_mib": rss_end, "gpu_start_mib": gpu_start, "gpu_end_mib": gpu_end,
            "adapter": adapter.name,
        });
        println!("{doc}");
    } else {
        let mib = |m: Option<f64>| m.map_or("?".into(), |m| format!("{m:.0}"));
        println!(
            "soak on {}: {} envs x {} steps = {env_steps} env-steps in {seconds:.1} s ({:.0}/s), actions in +-{s}, box {}: {resets} environments reset for non-finite state, {leaks} non-finite values reached an observation or a reward; resident memory {} -> {} -> {} MiB (after warm-up, halfway, at the end), GPU memory reserved {gpu_start:.0} -> {gpu_end:.0} MiB",
            adapter.name,
            args.envs,
            args.steps,
            env_steps as f64 / seconds,
            if args.free_box { "free" } else { "fixed" },
            mib(rss_start),
            mib(rss_mid),
            mib(rss_end)
        );
    }
    if leaks > 0 {
        bail!("{leaks} non-finite values reached observations or rewards");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Device;

    #[test]
    fn nonfinite_counts_nan_and_both_infinities() {
        let x = Tensor::<2>::from_floats([[1.0, f32::NAN, f32::INFINITY], [f32::NEG_INFINITY, -0.0, f32::MAX]], &Device::flex());
        assert_eq!(nonfinite(x).into_scalar::<i64>(), 3);
    }
}
