//! `grasp-gpu eval --stage rl|bc`: rolls a trained policy (its mean action) for one episode with the
//! box free, then the scripted grasp-and-lift, and reports how many boxes it lifted (src/eval/).
//! Writes eval.json into the log folder and, with --record, MP4 videos of the scene camera and of
//! the student's left and right cameras (docs/eval.md describes both).

use super::InputError;
use crate::config::Config;
use crate::eval::episode::box_offsets;
use crate::eval::recorder::Recorder;
use crate::eval::report::{Report, write};
use crate::eval::{Evaluation, Policy, Select, inputs, wilson};
use crate::gpu::NnDevice;
use crate::rl::Stage;
use crate::task::grasp::GraspEnv;
use crate::task::script::Phase;
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// rl: the PPO teacher on privileged state; bc: the vision student.
    #[arg(long, value_enum)]
    pub stage: Stage,
    #[command(flatten)]
    pub source: Source,
    /// Write MP4 videos of the scene camera and of the student's cameras into the log folder.
    #[arg(long)]
    pub record: bool,
    /// Videos are NAME_scene.mp4, NAME_left.mp4, NAME_right.mp4 (relative to the log folder).
    #[arg(long, default_value = "eval")]
    pub video_path: PathBuf,
    /// No window, even where a display exists.
    #[arg(long)]
    pub headless: bool,
    /// The teacher (--stage rl) observes each box this far (m) from where it is, in the table's
    /// plane, in a direction drawn per environment from the seed: how much of a perception error,
    /// such as the student's, the teacher's approach tolerates.
    #[arg(long, default_value_t = 0.0, value_parser = nonnegative)]
    pub box_error: f64,
    /// The student's pose head places the box and this teacher (model_<iter>.ckpt or an rsl_rl .pt)
    /// acts on it, with the hand's own pose (--stage bc): the student's perception with the
    /// teacher's control, in place of the student's action head.
    #[arg(long)]
    pub teacher: Option<PathBuf>,
    /// Episodes to evaluate (default: one per environment): rounds of -B environments, each round
    /// on new boxes (the reset draws each environment's next placement), the last cut to the count.
    #[arg(long)]
    pub episodes: Option<usize>,
    #[command(flatten)]
    pub pace: Pace,
}

/// Which trained policy, on how many environments (eval and view).
#[derive(clap::Args, Debug)]
pub struct Source {
    /// Experiment name: reads logs/<NAME>_<stage> (default: ppo.experiment, "grasp").
    #[arg(short = 'e', long)]
    pub exp_name: Option<String>,
    /// Environments evaluated at once (default: eval.num_envs, 10).
    #[arg(short = 'B', long)]
    pub num_envs: Option<usize>,
    /// Seed of the box placements (default: task.seed of the saved configuration).
    #[arg(long)]
    pub seed: Option<u32>,
    /// The policy to evaluate: our checkpoint (model_<iter>.ckpt) or an rsl_rl PyTorch checkpoint
    /// (.pt); its folder's config.toml applies if there is one (default: the newest in the log folder).
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// The student: the weights as Adam trained them, not their moving average (in a checkpoint
    /// trained with [bc] ema_decay > 0, which acts with the average by default).
    #[arg(long)]
    pub trained_weights: bool,
    /// Where the networks run (as for train).
    #[arg(long, value_enum, default_value_t = NnDevice::Auto)]
    pub nn_device: NnDevice,
    /// Parent folder of the log folders.
    #[arg(long, default_value = "logs")]
    pub logs: PathBuf,
}

impl Source {
    pub fn select(&self) -> Select {
        Select {
            exp_name: self.exp_name.clone(),
            num_envs: self.num_envs,
            seed: self.seed,
            checkpoint: self.checkpoint.clone(),
            trained_weights: self.trained_weights,
            logs: self.logs.clone(),
        }
    }
}

/// The live viewer's pace (eval and view).
#[derive(clap::Args, Debug)]
pub struct Pace {
    /// Pace of the viewer: this many times real time (1: 1 / sim.dt control steps per second).
    #[arg(long, default_value_t = 1.0, value_parser = positive)]
    pub speed: f64,
}

/// A finite number, > 0 or, with `zero`, >= 0.
fn number(s: &str, zero: bool) -> std::result::Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x.is_finite() && (x > 0.0 || zero && x == 0.0) => Ok(x),
        _ if zero => Err(format!("{s:?} is not a number >= 0")),
        _ => Err(format!("{s:?} is not a positive number")),
    }
}

fn nonnegative(s: &str) -> std::result::Result<f64, String> {
    number(s, true)
}

fn positive(s: &str) -> std::result::Result<f64, String> {
    number(s, false)
}

fn input(msg: String) -> anyhow::Error {
    InputError::msg(msg)
}

/// Whether a file can be created in `dir` (tried, then removed).
fn writable(dir: &Path) -> bool {
    let probe = dir.join(format!(".grasp-gpu-probe-{}", std::process::id()));
    let ok = std::fs::File::create(&probe).is_ok();
    let _ = std::fs::remove_file(&probe);
    ok
}

pub fn run(base: &Config, args: &Args) -> Result<()> {
    if args.box_error > 0.0 && args.stage != Stage::Rl {
        return Err(input(
            "--box-error moves the box that the teacher observes (--stage rl); the student sees the box in its views".into(),
        ));
    }
    if args.teacher.is_some() && args.stage != Stage::Bc {
        return Err(input("--teacher acts on the box that a student sees (--stage bc)".into()));
    }
    let inp = inputs(base, args.stage, &args.source.select())?;
    let episodes = args.episodes.unwrap_or(inp.n_env);
    if episodes == 0 {
        return Err(input("--episodes must be at least 1".into()));
    }
    if args.record && episodes > inp.n_env {
        return Err(input(format!("--record films one round: --episodes {episodes} needs -B {episodes} or more")));
    }
    let rounds = episodes.div_ceil(inp.n_env);
    if args.record {
        let prefix = inp.dir.join(&args.video_path);
        let folder = prefix.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        if folder != inp.dir && !writable(folder) {
            return Err(input(format!("--video-path {}: cannot write into {}", args.video_path.display(), folder.display())));
        }
    }
    let t0 = Instant::now();
    let cfg = &inp.cfg;
    let env = GraspEnv::new(cfg, inp.n_env)?;
    let gpu = env.sim.gpu;
    let (nn, on_cpu) = args.source.nn_device.pick(gpu);
    let mut policy = Policy::load(&inp, args.stage, &env, &nn).map_err(InputError::wrap)?;
    if let Some(t) = &args.teacher {
        policy = policy.controlled_by(t, cfg, &args.source.logs, &env, &nn)?;
    }
    let weights = match &policy {
        Policy::Student(_, _, which, _) => Some(*which),
        Policy::Teacher(_) => None,
    };
    std::fs::create_dir_all(&inp.dir).with_context(|| format!("cannot create {}", inp.dir.display()))?;
    let policy_steps = cfg.task.max_len(cfg.sim.dt) as usize;
    let total = policy_steps + cfg.eval.script_steps;
    eprintln!(
        "evaluating {} on {episodes} episodes, {rounds} round{} of {} environments (seed {}, box free): {policy_steps} policy steps, then {} scripted; environments on {}, networks on {}{}",
        inp.checkpoint.display(),
        if rounds == 1 { "" } else { "s" },
        inp.n_env,
        cfg.task.seed,
        cfg.eval.script_steps,
        gpu.adapter.name,
        if on_cpu { "the CPU (Burn flex)" } else { "the GPU" },
        args.teacher.as_ref().map_or(String::new(), |t| format!("; the teacher {} acts on the box the student sees", t.display()))
    );
    let recorder = if args.record {
        Some(Recorder::new(&env, cfg, &inp.dir.join(&args.video_path), policy_steps + cfg.eval.script_steps / 2)?)
    } else {
        None
    };
    // --box-error: one offset an episode, round r's environments taking r n_env.. (r + 1) n_env
    let offsets = (args.box_error > 0.0).then(|| box_offsets(cfg.task.seed, rounds * inp.n_env, args.box_error));
    let round_offsets = |r: usize| offsets.as_ref().map(|d| &d[r * inp.n_env..(r + 1) * inp.n_env]);
    let bar = super::progress::steps(total, Phase::Policy.name());
    let mut ev = Evaluation::new(args.stage, env, policy, nn, cfg, recorder, bar);
    ev.offset_boxes(round_offsets(0));
    ev.begin()?;
    match (!args.headless).then(crate::viewer::display) {
        Some(Ok(el)) => {
            let shown = crate::viewer::run(el, &mut ev, cfg, crate::viewer::Options { speed: args.pace.speed, shots: inp.dir.clone() })?;
            eprintln!("{}", shown.describe(cfg.sim.dt));
            if shown.closed {
                eprintln!("viewer closed at step {}/{total}: the evaluation goes on without it", ev.k);
            }
        }
        Some(Err(why)) => eprintln!("{why}: evaluating without the viewer (--headless says nothing)"),
        None => {}
    }
    let mut envs = Vec::with_capacity(rounds * inp.n_env);
    for r in 0..rounds {
        if r > 0 {
            ev.offset_boxes(round_offsets(r));
            ev.begin()?;
        }
        let round = ev.finish_round(round_offsets(r))?;
        if rounds > 1 {
            ev.bar.suspend(|| {
                eprintln!(
                    "round {}/{rounds}: lifted {}/{} ({:.1} s)",
                    r + 1,
                    round.iter().filter(|e| e.success).count(),
                    inp.n_env,
                    t0.elapsed().as_secs_f64()
                )
            });
        }
        envs.extend(round);
    }
    ev.bar.finish_and_clear();
    envs.truncate(episodes);

    let Evaluation { env, recorder, .. } = ev;
    let successes = envs.iter().filter(|e| e.success).count();
    let mut lifts: Vec<f32> = envs.iter().map(|e| e.lift).collect();
    lifts.sort_by(f32::total_cmp);
    let median = (lifts[(lifts.len() - 1) / 2] + lifts[lifts.len() / 2]) / 2.0;
    let videos = match recorder {
        Some(r) => Some(r.finish(cfg.eval.video_fps)?),
        None => None,
    };
    let report = Report {
        format: 1,
        stage: args.stage.name(),
        checkpoint: inp.checkpoint.display().to_string(),
        seed: cfg.task.seed,
        num_envs: inp.n_env,
        episodes,
        successes,
        success_rate: successes as f64 / episodes as f64,
        success_interval: wilson(successes, episodes),
        policy_steps,
        script_steps: cfg.eval.script_steps,
        nonfinite_resets: env.nonfinite_count()?,
        wall_time_s: t0.elapsed().as_secs_f64(),
        box_error: args.box_error,
        teacher: args.teacher.as_ref().map(|t| t.display().to_string()),
        envs,
        videos,
        weights,
    };
    let json = inp.dir.join("eval.json");
    write(&json, &report)?;
    // each failure by episode where they are few, else their counts by class
    let failed: Vec<(usize, &str)> = report.envs.iter().enumerate().filter_map(|(i, e)| e.failure.map(|f| (i, f))).collect();
    let failures: Vec<String> = match failed.len() {
        0..=20 => failed.iter().map(|(i, f)| format!("env {i} {f}")).collect(),
        _ => ["pose", "grasp", "slip"].iter().map(|c| format!("{} {c}", failed.iter().filter(|(_, f)| f == c).count())).collect(),
    };
    println!(
        "lifted {successes}/{episodes} boxes ({:.1}%, 95% interval {:.1} to {:.1}%) | lift median {:.3} m, min {:.3} m | {:.1} s{}{} | {}",
        100.0 * report.success_rate,
        100.0 * report.success_interval[0],
        100.0 * report.success_interval[1],
        median,
        lifts[0],
        report.wall_time_s,
        if failures.is_empty() { String::new() } else { format!(" | failed: {}", failures.join(", ")) },
        report.videos.as_ref().map_or(String::new(), |v| format!(" | videos {}, {}, {}", v.scene, v.left, v.right)),
        json.display()
    );
    if report.nonfinite_resets > 0 {
        eprintln!("warning: {} environments were reset for non-finite state during evaluation", report.nonfinite_resets);
    }
    Ok(())
}
