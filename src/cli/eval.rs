//! `grasp-gpu eval --stage rl|bc`: rolls a trained policy (its mean action) for one episode with the
//! box free, then the scripted grasp-and-lift (src/task/script.rs), and reports how many boxes it
//! lifted. Writes eval.json into the log folder and, with --record, MP4 videos of the scene camera
//! and of the student's left and right cameras (docs/eval.md describes both).

use super::InputError;
use super::train::{NnDevice, Stage};
use crate::config::Config;
use crate::render::image::{tile_rgb8, tile_size, write_rgb8_png};
use crate::render::video::Video;
use crate::render::{Renderer, Views};
use crate::rl::bc::Student;
use crate::rl::env::VecEnv;
use crate::rl::nets::Mlp;
use crate::rl::{checkpoint, distill, import};
use crate::task::grasp::{GraspEnv, with_box};
use crate::task::script::{Phase, Script, Snapshot, snapshot};
use crate::task::stereo::Cameras;
use anyhow::{Context, Result};
use burn::tensor::{Device, Tensor};
use serde::Serialize;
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

/// eval.json (documented in docs/eval.md; keep it compatible).
#[derive(Serialize)]
struct Report {
    format: u32,
    stage: &'static str,
    checkpoint: String,
    seed: u32,
    num_envs: usize,
    /// Episodes evaluated (envs holds one entry each): rounds of num_envs environments.
    episodes: usize,
    successes: usize,
    success_rate: f64,
    /// The success rate's 95% Wilson score interval, [low, high].
    success_interval: [f64; 2],
    policy_steps: usize,
    script_steps: usize,
    nonfinite_resets: u32,
    wall_time_s: f64,
    /// --box-error (m): how far the teacher observed each box from where it was.
    box_error: f64,
    /// With --teacher: the teacher that acted on the student's estimate of the box.
    #[serde(skip_serializing_if = "Option::is_none")]
    teacher: Option<String>,
    envs: Vec<EnvReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    videos: Option<VideoReport>,
    /// The student only: "average" (the moving average of its weights) or "trained".
    #[serde(skip_serializing_if = "Option::is_none")]
    weights: Option<&'static str>,
}

#[derive(Serialize)]
struct EnvReport {
    /// The box's pose after reset (m, quaternion w x y z).
    box_start: [f32; 7],
    /// The box centre's height at the end of each phase (m).
    box_height: PhaseHeights,
    /// How far the policy moved the box (m) and turned it (degrees) during its episode.
    box_moved: f32,
    box_turned_deg: f32,
    /// The reward's keypoint distance at the end of the policy's episode (m, summed over 7 points).
    keypoint_distance: f32,
    /// The hand pose the policy reached (the close phase's target).
    hand_reached: [f32; 7],
    /// Box centre height at the end of the lift phase above its start (m).
    lift: f32,
    success: bool,
    /// null, or why it failed: "pose" (the policy's episode moved the box by more than 1 cm or turned
    /// it by more than 10 degrees, or ended without the box between the open fingers), "grasp" (the
    /// box rose less than 2 cm), "slip" (it rose, but is not high enough or not between the fingers
    /// at the end of the lift).
    failure: Option<&'static str>,
    /// The student only: where its pose head placed the box at the policy's last step (position, m,
    /// and quaternion; `StudentOut::box_estimate`), and how far (m) that was from the box's centre.
    #[serde(skip_serializing_if = "Option::is_none")]
    box_seen: Option<[f32; 7]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    box_seen_error: Option<f32>,
    /// With --box-error: where the teacher observed the box, from where it was (m, x and y).
    #[serde(skip_serializing_if = "Option::is_none")]
    box_offset: Option<[f32; 2]>,
}

#[derive(Serialize)]
struct PhaseHeights {
    policy: f32,
    close: f32,
    lift: f32,
    carry: f32,
    home: f32,
}

#[derive(Serialize)]
struct VideoReport {
    scene: String,
    left: String,
    right: String,
    fps: f32,
    frames: u64,
    /// The scene camera's image at the end of the lift phase as a PNG, and its frame in the video.
    still: String,
    still_frame: u64,
}

/// The log folder's configuration and checkpoint, checked before anything runs or is written.
pub(super) struct Inputs {
    pub cfg: Config,
    pub checkpoint: PathBuf,
    pub dir: PathBuf,
    pub n_env: usize,
    pub trained_weights: bool,
}

fn input(msg: String) -> anyhow::Error {
    InputError::msg(msg)
}

pub(super) fn inputs(base: &Config, stage: Stage, args: &Source) -> Result<Inputs> {
    let exp = args.exp_name.clone().unwrap_or_else(|| base.ppo.experiment.clone());
    let dir = args.logs.join(format!("{exp}_{}", stage.name()));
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
    let (cfg, n_env) = settle(cfg, args)?;
    if args.trained_weights && stage != Stage::Bc {
        return Err(input("--trained-weights picks a student's weights (--stage bc)".into()));
    }
    Ok(Inputs { cfg, checkpoint: ckpt, dir, n_env, trained_weights: args.trained_weights })
}

/// What evaluation changes in a configuration: the box free, `--seed`; and the environments
/// (`-B`, default eval.num_envs).
pub(super) fn settle(mut cfg: Config, args: &Source) -> Result<(Config, usize)> {
    cfg.task.box_free = true;
    if let Some(s) = args.seed {
        cfg.task.seed = s;
    }
    let n_env = args.num_envs.unwrap_or(cfg.eval.num_envs);
    if n_env == 0 {
        return Err(input("-B/--num-envs must be at least 1".into()));
    }
    Ok((cfg, n_env))
}

/// Whether a file can be created in `dir` (tried, then removed).
fn writable(dir: &Path) -> bool {
    let probe = dir.join(format!(".grasp-gpu-probe-{}", std::process::id()));
    let ok = std::fs::File::create(&probe).is_ok();
    let _ = std::fs::remove_file(&probe);
    ok
}

/// The evaluated policy: the teacher's actor on the privileged observations, or the student on
/// what its cameras see.
// One policy an evaluation, never stored in bulk: its size does not matter.
#[allow(clippy::large_enum_variant)]
pub(super) enum Policy {
    Teacher(Mlp),
    /// The student, its cameras, which weights act: "average" or "trained" (eval.json's `weights`),
    /// and with --teacher the teacher that acts on the box the student sees.
    Student(Student, Cameras, &'static str, Option<Control>),
}

/// --teacher: the teacher's actor, acting on the student's box estimate smoothed over the episode.
pub(super) struct Control {
    actor: Mlp,
    /// The smoothed estimate (n, 7); None before the episode's first step.
    seen: Option<Tensor<2>>,
}

/// Each step's estimate enters the smoothed one with weight 1 - SMOOTHING (a time constant of 10
/// control steps, 0.1 s). On one student (pw30, checkpoint 110, `-B 100 --seed 1`) the teacher
/// lifted 77 boxes on the raw estimates and 86 on these (88 on the first frame's alone, which
/// cannot follow a box that moves).
const SMOOTHING: f32 = 0.9;

impl Control {
    /// The estimate to act on after this step's `seen` (n, 7): positions and (same-hemisphere)
    /// quaternions averaged, the quaternion normalised.
    fn smooth(&mut self, seen: Tensor<2>) -> Tensor<2> {
        let s = match self.seen.take() {
            None => seen,
            Some(prev) => {
                let avg = prev * SMOOTHING + seen * (1.0 - SMOOTHING);
                Tensor::cat(vec![avg.clone().narrow(1, 0, 3), crate::rl::bc::unit_rows(avg.narrow(1, 3, 4))], 1)
            }
        };
        self.seen = Some(s.clone());
        s
    }

    fn restart(&mut self) {
        self.seen = None;
    }
}

impl Policy {
    pub fn load(inp: &Inputs, stage: Stage, env: &GraspEnv, dev: &Device) -> Result<Self> {
        let cfg = &inp.cfg;
        match stage {
            Stage::Rl => Ok(Policy::Teacher(
                checkpoint::load_teacher(&inp.checkpoint, &cfg.ppo, env.obs_groups()[0].1, env.num_actions(), dev)?.actor,
            )),
            Stage::Bc => {
                let cams = Cameras::new(env, cfg)?;
                let b = distill::read(&inp.checkpoint, &cfg.bc, cams.image_shape())?;
                // the model block is what acts: the weights' moving average where the fourth block holds the trained ones
                let (weights, which) = match (inp.trained_weights, b.trained) {
                    (false, Some(_)) => (b.model, "average"),
                    (false, None) => (b.model, "trained"),
                    (true, Some(trained)) => (trained, "trained"),
                    (true, None) => anyhow::bail!(
                        "{}: --trained-weights, but this student holds one set of weights (trained without [bc] ema_decay)",
                        inp.checkpoint.display()
                    ),
                };
                let student = checkpoint::load_record(&inp.checkpoint, Student::new(&cfg.bc, dev), weights)?;
                Ok(Policy::Student(student, cams, which, None))
            }
        }
    }

    /// The deterministic action (the teacher's mean; the student in inference mode) for the state
    /// `obs` describes; for the student also where its pose head places the box (n, 7: its
    /// estimate, `StudentOut::box_estimate`) and how far that is from where the box is (n, m).
    pub fn act(&mut self, env: &GraspEnv, obs: Tensor<2>, dev: &Device) -> (Tensor<2>, Option<(Tensor<2>, Tensor<1>)>) {
        match self {
            Policy::Teacher(actor) => (actor.forward(obs.to_device(dev)), None),
            Policy::Student(student, cams, _, control) => {
                let v = cams.vision(env);
                let out = student.forward(v.images.to_device(dev), v.hand.to_device(dev));
                let seen = out.box_estimate();
                let off = seen.clone().narrow(1, 0, 3) - v.box_pose.to_device(dev).narrow(1, 0, 3);
                let action = match control {
                    Some(c) => {
                        let seen = c.smooth(seen.clone());
                        c.actor.forward(with_box(obs.to_device(dev), seen))
                    }
                    None => out.action,
                };
                (action, Some((seen, off.square().sum_dim(1).sqrt().squeeze_dim::<1>(1))))
            }
        }
    }

    /// --teacher: this teacher acts on the box the student sees.
    fn controlled_by(self, teacher: &Path, base: &Config, logs: &Path, env: &GraspEnv, dev: &Device) -> Result<Self> {
        let Policy::Student(student, cams, which, _) = self else { anyhow::bail!("--teacher acts on a student's perception (--stage bc)") };
        let (path, ppo) = super::train::find_teacher(base, Some(teacher), logs)?;
        let actor = checkpoint::load_teacher(&path, &ppo, env.obs_groups()[0].1, env.num_actions(), dev).map_err(InputError::wrap)?.actor;
        Ok(Policy::Student(student, cams, which, Some(Control { actor, seen: None })))
    }

    /// A new episode: nothing seen yet.
    fn restart(&mut self) {
        if let Policy::Student(.., Some(c)) = self {
            c.restart();
        }
    }
}

/// The three videos, and the views they are rendered from.
struct Recorder {
    renderer: Renderer,
    scene: Views,
    student: Views,
    videos: [Video; 3],
    paths: [PathBuf; 3],
    still: PathBuf,
    still_step: usize,
    every: usize,
    cols: usize,
    scale: usize,
}

impl Recorder {
    fn new(env: &GraspEnv, cfg: &Config, prefix: &Path, still_step: usize) -> Result<Self> {
        let renderer = Renderer::new(&env.sim, cfg)?;
        let n = env.state.n_env;
        let (scene, student) = (renderer.scene(n)?, renderer.student(n)?);
        let fps = cfg.eval.video_fps;
        let name = |s: &str| PathBuf::from(format!("{}_{s}", prefix.display()));
        let paths = ["scene.mp4", "left.mp4", "right.mp4"].map(name);
        // Student views tiled on a square-ish grid, enlarged, but no wider than 1280 pixels.
        let [_, _, h, w] = student.shape;
        let cols = (n as f64).sqrt().ceil() as usize;
        let scale = cfg.eval.camera_scale.min((1280 / (cols * w)).max(1));
        let [_, _, sh, sw] = scene.shape;
        let tiled = tile_size(n, cols, w, h, scale);
        let videos = [
            Video::create(&paths[0], sw, sh, fps)?,
            Video::create(&paths[1], tiled.0, tiled.1, fps)?,
            Video::create(&paths[2], tiled.0, tiled.1, fps)?,
        ];
        let every = cfg.eval.frame_every(cfg.sim.dt);
        Ok(Self {
            renderer,
            scene,
            student,
            videos,
            paths,
            still: name("scene.png"),
            still_step: still_step / every * every,
            every,
            cols,
            scale,
        })
    }

    /// Before control step `k`: a frame of every video when k falls on the frame rate.
    fn frame(&mut self, env: &GraspEnv, k: usize) -> Result<()> {
        if !k.is_multiple_of(self.every) {
            return Ok(());
        }
        let (sim, s) = (&env.sim, &env.state);
        sim.kinematics(s);
        self.renderer.render(s, &self.scene);
        self.renderer.render(s, &self.student);
        let px = self.scene.read(sim.gpu)?;
        let [_, _, h, w] = self.scene.shape;
        let (rgb, ..) = tile_rgb8(1, 1, w, h, 1, |_| &px);
        self.videos[0].push(&rgb)?;
        if k == self.still_step {
            write_rgb8_png(&self.still, &rgb, w, h)?;
        }
        let st = self.student.read(sim.gpu)?;
        let [n, ch, h, w] = self.student.shape;
        for cam in 0..2 {
            let (rgb, ..) = tile_rgb8(n, self.cols, w, h, self.scale, |i| &st[(i * ch + 3 * cam) * h * w..][..3 * h * w]);
            self.videos[1 + cam].push(&rgb)?;
        }
        Ok(())
    }

    fn finish(self, fps: f32) -> Result<VideoReport> {
        let [scene, left, right] = self.videos;
        let frames = scene.finish()?;
        left.finish()?;
        right.finish()?;
        let show = |p: &PathBuf| p.display().to_string();
        Ok(VideoReport {
            scene: show(&self.paths[0]),
            left: show(&self.paths[1]),
            right: show(&self.paths[2]),
            fps,
            frames,
            still: show(&self.still),
            still_frame: (self.still_step / self.every) as u64,
        })
    }
}

/// Angle (degrees) between two unit quaternions, whatever their signs.
fn turned_deg(a: &[f32], b: &[f32]) -> f32 {
    use crate::model::pose::quat;
    quat([a[0], a[1], a[2], a[3]]).angle_between(quat([b[0], b[1], b[2], b[3]])).to_degrees()
}

/// An evaluation in progress: the policy's episode, then the script, one control step at a time, so
/// that the viewer can pace it (headless, it simply runs to the end).
struct Evaluation {
    stage: Stage,
    env: GraspEnv,
    policy: Policy,
    nn: Device,
    script: Script,
    recorder: Option<Recorder>,
    policy_steps: usize,
    total: usize,
    /// Control steps done (policy, then scripted).
    k: usize,
    obs: Tensor<2>,
    /// With --box-error: added to the box pose (n, 7) the teacher observes.
    box_offset: Option<Tensor<2>>,
    /// Every environment after reset, and at the end of each phase so far.
    start: Vec<Snapshot>,
    ends: Vec<Vec<Snapshot>>,
    reached: Vec<[f32; 7]>,
    /// The student's: Policy::act's box estimate (n x 7) and its error (n) at the policy's last step.
    seen: Option<(Vec<f32>, Vec<f32>)>,
    bar: indicatif::ProgressBar,
    t0: Instant,
}

impl Evaluation {
    /// Resets every environment and starts at step 0.
    fn begin(&mut self) -> Result<()> {
        self.obs = self.env.reset(false)?.policy()?;
        self.policy.restart();
        self.start = snapshot(&self.env.sim, &self.env.state, &self.env.opt)?;
        self.ends.clear();
        self.k = 0;
        self.bar.set_position(0);
        self.bar.set_prefix(Phase::Policy.name());
        Ok(())
    }

    fn phase(&self) -> Phase {
        match self.k.checked_sub(self.policy_steps) {
            None => Phase::Policy,
            Some(j) => self.script.phase(j.min(self.script.cfg.script_steps - 1)),
        }
    }

    /// Off a terminal the bar is hidden: one line per phase instead.
    fn phase_done(&self, phase: Phase) {
        if self.bar.is_hidden() {
            eprintln!("{} done: {}/{} steps, {:.1} s", phase.name(), self.k + 1, self.total, self.t0.elapsed().as_secs_f64());
        }
    }

    fn snapshot(&self) -> Result<Vec<Snapshot>> {
        snapshot(&self.env.sim, &self.env.state, &self.env.opt)
    }

    fn step_once(&mut self) -> Result<()> {
        let k = self.k;
        if let Some(r) = self.recorder.as_mut() {
            r.frame(&self.env, k)?;
        }
        if k < self.policy_steps {
            let obs = match &self.box_offset {
                Some(d) => with_box(self.obs.clone(), self.obs.clone().narrow(1, 7, 7) + d.clone()),
                None => self.obs.clone(),
            };
            let (action, seen) = self.policy.act(&self.env, obs, &self.nn);
            let gpu = self.env.sim.gpu;
            self.obs = self.env.step(action.to_device(&gpu.device))?.obs.policy()?;
            if k + 1 == self.policy_steps {
                let read = |t: burn::tensor::TensorData| t.try_to_vec::<f32>().map_err(|e| anyhow::anyhow!("{e:?}"));
                self.seen = seen.map(|(at, off)| Ok::<_, anyhow::Error>((read(at.into_data())?, read(off.into_data())?))).transpose()?;
                self.ends.push(self.snapshot()?);
                self.reached = self.ends[0].iter().map(|s| s.hand).collect();
                self.phase_done(Phase::Policy);
            }
        } else {
            let j = k - self.policy_steps;
            let phase = self.script.phase(j);
            self.bar.set_prefix(phase.name());
            self.script.step(&self.env.sim, &self.env.state, &self.reached, j);
            if j + 1 == self.script.cfg.script_steps || self.script.phase(j + 1) != phase {
                self.ends.push(self.snapshot()?);
                self.phase_done(phase);
            }
        }
        self.k += 1;
        self.bar.inc(1);
        Ok(())
    }

    /// Boxes lifted so far: none before the lift phase, the boxes up during it, then the result.
    fn lifted(&self) -> Result<usize> {
        let count = |at: &[Snapshot]| self.start.iter().zip(at).filter(|(s0, s)| self.script.lifted(s0.box_pose[2], s)).count();
        Ok(match self.ends.get(2) {
            Some(end_of_lift) => count(end_of_lift),
            None if self.phase() == Phase::Lift => count(&self.snapshot()?),
            None => 0,
        })
    }
}

impl Evaluation {
    /// Each environment's episode, once the round is done; `offsets` are its --box-error offsets.
    fn reports(&self, cfg: &Config, offsets: Option<&[[f32; 2]]>) -> Vec<EnvReport> {
        let (start, ends) = (&self.start, &self.ends);
        (0..self.env.state.n_env)
            .map(|i| {
                let (s0, pol, lift) = (&start[i], &ends[0][i], &ends[2][i]);
                let moved = (0..3).map(|k| (pol.box_pose[k] - s0.box_pose[k]).powi(2)).sum::<f32>().sqrt();
                let turned = turned_deg(&pol.box_pose[3..], &s0.box_pose[3..]);
                let rise = lift.box_pose[2] - s0.box_pose[2];
                let success = self.script.lifted(s0.box_pose[2], lift);
                let straddled =
                    crate::task::script::between([pol.box_pose[0], pol.box_pose[1], pol.box_pose[2]], pol.pads, cfg.eval.success_radius);
                let failure = match () {
                    _ if success => None,
                    _ if moved > 0.01 || turned > 10.0 || !straddled => Some("pose"),
                    _ if rise < 0.02 => Some("grasp"),
                    _ => Some("slip"),
                };
                let z = |p: usize| ends[p][i].box_pose[2];
                EnvReport {
                    box_start: s0.box_pose,
                    box_height: PhaseHeights { policy: z(0), close: z(1), lift: z(2), carry: z(3), home: z(4) },
                    box_moved: moved,
                    box_turned_deg: turned,
                    keypoint_distance: pol.keypoint_distance,
                    hand_reached: pol.hand,
                    lift: rise,
                    success,
                    failure,
                    box_seen: self.seen.as_ref().map(|(at, _)| std::array::from_fn(|k| at[7 * i + k])),
                    box_seen_error: self.seen.as_ref().map(|(_, off)| off[i]),
                    box_offset: offsets.map(|d| d[i]),
                }
            })
            .collect()
    }
}

impl crate::viewer::Show for Evaluation {
    fn env(&self) -> &GraspEnv {
        &self.env
    }

    fn step(&mut self) -> Result<()> {
        self.step_once()
    }

    fn done(&self) -> bool {
        self.k == self.total
    }

    fn restart(&mut self) -> Result<bool> {
        if self.recorder.is_some() {
            eprintln!("viewer: no restart while --record writes the videos");
            return Ok(false);
        }
        self.begin()?;
        Ok(true)
    }

    fn status(&self) -> Result<String> {
        Ok(format!(
            "grasp-gpu eval {} | {} | step {}/{} | lifted {}/{}",
            self.stage.name(),
            self.phase().name(),
            self.k,
            self.total,
            self.lifted()?,
            self.env.state.n_env
        ))
    }
}

/// The 95% Wilson score interval of a success rate, k of n (n > 0): where the true rate lies,
/// without the normal approximation's overshoot past 0 and 1 at small n or extreme rates.
pub fn wilson(k: usize, n: usize) -> [f64; 2] {
    const Z: f64 = 1.959964; // the normal's 97.5% quantile
    let (n, p) = (n as f64, k as f64 / n as f64);
    let centre = (p + Z * Z / (2.0 * n)) / (1.0 + Z * Z / n);
    let half = Z / (1.0 + Z * Z / n) * (p * (1.0 - p) / n + Z * Z / (4.0 * n * n)).sqrt();
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

/// Per environment, the box's offset (m, x and y) at distance `r` in a direction drawn from `seed`.
fn box_offsets(seed: u32, n: usize, r: f64) -> Vec<[f32; 2]> {
    (0..n as u32)
        .map(|i| {
            let a = std::f32::consts::TAU * crate::twin::rng::rand01(seed, i, 0xB0E5);
            [r as f32 * a.cos(), r as f32 * a.sin()]
        })
        .collect()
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
    let inp = inputs(base, args.stage, &args.source)?;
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
    let script = Script::new(&cfg.eval);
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
    let obs = Tensor::zeros([1, 1], &gpu.device);
    // --box-error: one offset an episode, round r's environments taking r n_env.. (r + 1) n_env
    let offsets = (args.box_error > 0.0).then(|| box_offsets(cfg.task.seed, rounds * inp.n_env, args.box_error));
    let round_offsets = |r: usize| offsets.as_ref().map(|d| &d[r * inp.n_env..(r + 1) * inp.n_env]);
    let offset_tensor = |r: usize| {
        round_offsets(r).map(|d| {
            let rows: Vec<f32> = d.iter().flat_map(|&[x, y]| [x, y, 0.0, 0.0, 0.0, 0.0, 0.0]).collect();
            Tensor::<2>::from_data(burn::tensor::TensorData::new(rows, [inp.n_env, 7]), &gpu.device)
        })
    };
    let bar = super::progress::steps(total, Phase::Policy.name());
    let box_offset = offset_tensor(0);
    let mut ev = Evaluation {
        stage: args.stage,
        env,
        policy,
        nn,
        script,
        recorder,
        policy_steps,
        total,
        k: 0,
        obs,
        box_offset,
        start: vec![],
        ends: vec![],
        reached: vec![],
        seen: None,
        bar,
        t0,
    };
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
            ev.box_offset = offset_tensor(r);
            ev.begin()?;
        }
        while ev.k < total {
            ev.step_once()?;
        }
        let round = ev.reports(cfg, round_offsets(r));
        if rounds > 1 {
            ev.bar.suspend(|| {
                eprintln!(
                    "round {}/{rounds}: lifted {}/{} ({:.1} s)",
                    r + 1,
                    round.iter().filter(|e| e.success).count(),
                    inp.n_env,
                    ev.t0.elapsed().as_secs_f64()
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
    let tmp = json.with_extension("json.partial");
    std::fs::write(&tmp, serde_json::to_string_pretty(&report)?).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, &json).with_context(|| format!("cannot write {}", json.display()))?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::TensorData;

    #[test]
    fn the_wilson_interval_matches_known_values() {
        // 85 of 100 is 77 to 91%, 90 of 100 83 to 94%; 450 of 500 87.1 to 92.3%; none of 10 at most
        // 27.75% (the published tables of Wilson's score interval at z = 1.96), all of 10 its mirror
        let close = |k: usize, n: usize, want: [f64; 2], tol: f64| {
            let got = wilson(k, n);
            assert!((got[0] - want[0]).abs() < tol && (got[1] - want[1]).abs() < tol, "{k}/{n}: {got:?}, not {want:?}");
        };
        close(85, 100, [0.7672, 0.9069], 1e-4);
        close(90, 100, [0.8256, 0.9448], 1e-4);
        close(450, 500, [0.8706, 0.9233], 1e-4);
        close(0, 10, [0.0, 0.2775], 1e-4);
        close(10, 10, [0.7225, 1.0], 1e-4);
    }

    #[test]
    fn control_smooths_the_estimates_over_an_episode_and_restarts_with_it() {
        let dev = Device::flex();
        let pose = |v: [f32; 7]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [1, 7]), &dev);
        let close = |t: Tensor<2>, b: &[f32]| {
            let a = t.into_data().try_to_vec::<f32>().unwrap();
            assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6), "{a:?} != {b:?}");
        };
        let mut c = Control { actor: Mlp::new(14, &[4], 6, &dev), seen: None };
        let (a, b) = ([0.4, 0.1, 0.03, 0.0, 1.0, 0.0, 0.0], [0.5, 0.0, 0.05, 0.0, 0.0, 1.0, 0.0]);
        // the first estimate as it is, then 0.9 of the last plus 0.1 of the new, the quaternion of unit length
        close(c.smooth(pose(a)), &a);
        let n = 0.82f32.sqrt();
        close(c.smooth(pose(b)), &[0.41, 0.09, 0.032, 0.0, 0.9 / n, 0.1 / n, 0.0]);
        // a new episode forgets the last one
        c.restart();
        close(c.smooth(pose(b)), &b);
    }
}
