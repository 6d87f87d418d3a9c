//! One typed configuration, TOML in and out. Defaults are configs/grasp.toml: the reference recipe but
//! where docs/recipe.md says they depart from it, so an empty file, or no file, gives the default run
//! and configs/reference_recipe.toml the reference's. The default file and the robot are compiled in:
//! the binary runs from any folder without the checkout.

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Bad input from the user (a config, an input file, an argument): exit code 2.
#[derive(Debug)]
pub struct InputError(pub String);

impl InputError {
    pub fn wrap(e: anyhow::Error) -> anyhow::Error {
        Self::msg(format!("{e:#}"))
    }

    /// Bad input that `msg` describes.
    pub fn msg(msg: impl std::fmt::Display) -> anyhow::Error {
        anyhow::Error::new(InputError(msg.to_string()))
    }
}

impl std::fmt::Display for InputError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for InputError {}

/// The default configuration, documented key by key (configs/grasp.toml; equal to `Config::default()`).
pub const DEFAULT_TOML: &str = include_str!("../configs/grasp.toml");

/// The Franka Panda of the reference recipe (assets/franka_panda.urdf): primitives only, so the text
/// is all there is to embed.
pub const BUILT_IN_URDF: &str = include_str!("../assets/franka_panda.urdf");

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub robot: RobotConfig,
    pub sim: SimConfig,
    pub control: ControlConfig,
    pub ik: IkConfig,
    pub task: TaskConfig,
    pub ppo: PpoConfig,
    pub render: RenderConfig,
    pub eval: EvalConfig,
    pub bc: BcConfig,
}

/// A pinhole camera: up = +z unless set; the image is width x height pixels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// Position and the point it looks at (m, world frame).
    pub pos: [f32; 3],
    pub look_at: [f32; 3],
    #[serde(default = "up_z")]
    pub up: [f32; 3],
    /// Vertical field of view (degrees, in (0, 180)).
    pub fovy_deg: f32,
    pub width: u32,
    pub height: u32,
}

fn up_z() -> [f32; 3] {
    [0.0, 0.0, 1.0]
}

/// The rasterizer (docs/recipe.md): the student's cameras, the scene camera for videos,
/// and how the scene is lit and coloured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RenderConfig {
    /// The student's cameras, left then right: images (n, 3 * cameras, height, width).
    pub cameras: Vec<CameraConfig>,
    /// The scene camera (viewer, videos) over several environments laid out on a grid.
    pub scene_camera: CameraConfig,
    /// Grid spacing of the environments in the scene camera's view (m).
    pub env_spacing: f32,
    /// Direction towards the directional light (world frame, normalised on use).
    pub light_dir: [f32; 3],
    /// Ambient share of the light: colour = albedo * (ambient + (1 - ambient) * max(0, n . light)).
    pub ambient: f32,
    /// The ground's two checker colours (RGB in [0, 1]) and the checker square (m).
    pub ground_rgb: [[f32; 3]; 2],
    pub checker_size: f32,
    /// Where no surface is (sky), and the distance beyond which the ground is not drawn (m).
    pub background_rgb: [f32; 3],
    pub far: f32,
    /// Colour of the task's box.
    pub box_rgb: [f32; 3],
}

impl Default for RenderConfig {
    fn default() -> Self {
        let cam = |pos, look_at, fovy_deg, width, height| CameraConfig { pos, look_at, up: up_z(), fovy_deg, width, height };
        Self {
            cameras: vec![cam([1.25, 0.3, 0.3], [0.0; 3], 60.0, 64, 64), cam([1.25, -0.3, 0.3], [0.0; 3], 60.0, 64, 64)],
            scene_camera: cam([2.5, -1.0, 2.5], [0.5, -0.3, 0.1], 55.0, 640, 480),
            env_spacing: 1.0,
            light_dir: [0.4, -0.3, 1.0],
            ambient: 0.35,
            ground_rgb: [[0.13, 0.17, 0.22], [0.2, 0.25, 0.31]],
            checker_size: 0.5,
            background_rgb: [0.04, 0.07, 0.11],
            far: 30.0,
            box_rgb: [0.9, 0.05, 0.05],
        }
    }
}

/// Images larger than this on a side are refused (a typo, not a camera).
pub const MAX_IMAGE_SIDE: u32 = 8192;

impl CameraConfig {
    /// A camera that yields a real image: distinct look-at, up not along the view, fov in (0, 180),
    /// size in 1..=MAX_IMAGE_SIDE.
    pub fn check(&self, name: &str) -> Result<()> {
        let d = [0, 1, 2].map(|i| self.look_at[i] - self.pos[i]);
        let n = |v: [f32; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        let finite = self.pos.iter().chain(&self.look_at).chain(&self.up).all(|x| x.is_finite());
        if !finite || n(d) < 1e-6 {
            bail!("{name}: look_at must differ from pos (both finite), got pos {:?} look_at {:?}", self.pos, self.look_at);
        }
        let [a, b, c] = self.up;
        let x = [d[1] * c - d[2] * b, d[2] * a - d[0] * c, d[0] * b - d[1] * a];
        if n(self.up) < 1e-6 || n(x) < 1e-4 * n(d) * n(self.up) {
            bail!("{name}: up {:?} must not be zero or parallel to the view direction {:?}", self.up, d);
        }
        if !(self.fovy_deg > 0.0 && self.fovy_deg < 180.0) {
            bail!("{name}: fovy_deg must be in (0, 180), got {}", self.fovy_deg);
        }
        if !(1..=MAX_IMAGE_SIDE).contains(&self.width) || !(1..=MAX_IMAGE_SIDE).contains(&self.height) {
            bail!("{name}: width and height must be in 1..={MAX_IMAGE_SIDE}, got {} x {}", self.width, self.height);
        }
        Ok(())
    }
}

/// Stage 1, the PPO teacher (the rsl_rl recipe, docs/recipe.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    pub experiment: String,
    pub num_envs: usize,
    pub max_iterations: usize,
    pub steps_per_env: usize,
    pub actor_hidden: Vec<usize>,
    pub critic_hidden: Vec<usize>,
    /// Initial action standard deviation (one learned value per action dimension).
    pub init_std: f32,
    pub clip: f32,
    pub gamma: f32,
    pub lam: f32,
    pub learning_rate: f64,
    /// "adaptive" (KL-driven, as rsl_rl) or "fixed".
    pub schedule: String,
    pub desired_kl: f32,
    pub entropy_coef: f32,
    pub value_loss_coef: f32,
    pub clipped_value_loss: bool,
    pub max_grad_norm: f32,
    pub epochs: usize,
    pub mini_batches: usize,
    /// Checkpoint every this many iterations (and at the end).
    pub save_interval: usize,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            experiment: "grasp".into(),
            num_envs: 2048,
            max_iterations: 250,
            steps_per_env: 24,
            actor_hidden: vec![256, 256, 128],
            critic_hidden: vec![256, 256, 128],
            init_std: 1.0,
            clip: 0.2,
            gamma: 0.99,
            lam: 0.95,
            learning_rate: 3e-4,
            schedule: "adaptive".into(),
            desired_kl: 0.01,
            entropy_coef: 0.0,
            value_loss_coef: 1.0,
            clipped_value_loss: true,
            max_grad_norm: 1.0,
            epochs: 5,
            mini_batches: 4,
            save_interval: 100,
        }
    }
}

/// The grasp task: reset distribution, episode, reward (docs/recipe.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TaskConfig {
    /// Seed of the per-environment random streams (box placement, initial episode lengths).
    pub seed: u32,
    /// Episode length (s); episodes end after episode_length_s / sim.dt control steps.
    pub episode_length_s: f32,
    /// Box reset ranges: uniform x, y (m), yaw about z (rad); fixed height z (m).
    pub box_x: [f32; 2],
    pub box_y: [f32; 2],
    pub box_yaw: [f32; 2],
    pub box_z: f32,
    /// Keypoints sit this far from a frame's origin along +-x, +-y, +-z (m).
    pub keypoint_offset: f32,
    /// The gripper frame is the finger midpoint lowered by this (m, world z).
    pub tip_offset: f32,
    /// reward = exp(-keypoint distance) * reward_scale * sim.dt.
    pub reward_scale: f32,
    /// The box's full extents (m), along its own x, y, z.
    pub box_size: [f32; 3],
    /// kg/m^3 (600: the reference's default for simple objects, 0.0864 kg for the recipe's box).
    pub box_density: f32,
    /// Coulomb friction against the ground.
    pub box_friction: f32,
    /// true: a free body on the ground (evaluation always); false: the box stays where reset put it
    /// (the reference's training).
    pub box_free: bool,
    /// With the box free in training: an episode ends (no time-out, so no bootstrap) once the box has
    /// moved more than knock_m (m) in the table's plane from where the reset put it, or tipped by
    /// more than knock_deg; 0 never ends one. Evaluation never ends an episode early.
    pub knock_m: f32,
    pub knock_deg: f32,
}

impl Default for TaskConfig {
    fn default() -> Self {
        let q = std::f32::consts::FRAC_PI_4;
        Self {
            seed: 1,
            episode_length_s: 3.0,
            box_x: [0.2, 0.6],
            box_y: [-0.25, 0.25],
            box_yaw: [-q, q],
            box_z: 0.025,
            keypoint_offset: 0.5,
            tip_offset: 0.045,
            reward_scale: 1.0,
            box_size: [0.08, 0.03, 0.06],
            box_density: 600.0,
            box_friction: 1.0,
            box_free: true,
            knock_m: 0.005,
            knock_deg: 5.0,
        }
    }
}

impl TaskConfig {
    /// The box as a rigid body.
    pub fn free_box(&self) -> crate::layout::model::FreeBox {
        let volume: f32 = self.box_size.iter().product();
        crate::layout::model::FreeBox::solid(self.box_size, self.box_density * volume, self.box_friction, self.box_free)
    }

    /// Control steps per episode.
    pub fn max_len(&self, dt: f32) -> u32 {
        (self.episode_length_s / dt).round() as u32
    }
}

/// Stage 2, the vision student distilled from the teacher (docs/recipe.md, "Stage 2"): its network and update.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BcConfig {
    /// Environments collecting the student's experience (-B).
    pub num_envs: usize,
    /// Output channels of the shared CNN's 3x3 convolutions (the first stride 1, the others 2), each
    /// followed by BatchNorm and ReLU.
    pub conv_channels: Vec<usize>,
    /// Adaptive average pooling to pool x pool cells per channel: the features of one view.
    pub pool: usize,
    /// Each view's features also carry, per channel of the last convolution, its keypoint: the
    /// expected image position under a softmax over the channel's map (not in the reference).
    pub keypoints: bool,
    /// Width of the fusion layer over both views' features (ReLU, then dropout).
    pub fusion: usize,
    pub dropout: f64,
    /// The action head on the fused features plus the 7-float hand pose, and the pose head
    /// (-> box position + quaternion), hidden widths.
    pub action_hidden: Vec<usize>,
    pub pose_hidden: Vec<usize>,
    /// true: one pose head on the fused features of both views, where the disparity between them
    /// carries the box's depth along the cameras' axes; false: the reference's pose head on each
    /// view's own features (two estimates, two losses).
    pub stereo_pose: bool,
    /// true: the pose loss divides each position axis by the spread of the box's placement along it
    /// and the orientation term by its value at one spread of yaw (`PoseScale`); false: metres and
    /// the raw quaternion term, the reference's.
    pub pose_scaled: bool,
    /// Adam's learning rate and the global grad-norm clip (applied before the step).
    pub learning_rate: f64,
    pub max_grad_norm: f32,
    /// Loss = MSE(action) + pose_weight x (the pose losses); 1 is the reference's sum.
    pub pose_weight: f32,
    /// DAgger fallback: an environment executes the student's action where it is within this
    /// (Euclidean) distance of the teacher's, else the teacher's.
    pub dagger_threshold: f32,
    /// The student that acts, is saved and is evaluated: an exponential moving average of the trained
    /// weights (and BatchNorm statistics) with this decay per update; 0 takes the trained weights.
    pub ema_decay: f64,
    /// Steps collected from every environment per iteration, and the FIFO buffer's length in steps
    /// (it holds buffer_steps x num_envs samples).
    pub steps_per_env: usize,
    pub buffer_steps: usize,
    /// Each iteration: epochs passes over the filled buffer, each in mini_batches random mini-batches.
    pub epochs: usize,
    pub mini_batches: usize,
    pub max_iterations: usize,
    /// TensorBoard scalars every log_interval iterations, a checkpoint every save_interval.
    pub log_interval: usize,
    pub save_interval: usize,
}

impl Default for BcConfig {
    /// Where these depart from the reference recipe (configs/reference_recipe.toml), docs/recipe.md
    /// says why.
    fn default() -> Self {
        Self {
            num_envs: 1000,
            conv_channels: vec![8, 16, 32],
            pool: 4,
            keypoints: true,
            fusion: 512,
            dropout: 0.1,
            action_hidden: vec![128, 128, 64],
            pose_hidden: vec![64, 64],
            stereo_pose: false,
            pose_scaled: false,
            learning_rate: 1e-3,
            max_grad_norm: 1.0,
            pose_weight: 1.0,
            dagger_threshold: 1.0,
            ema_decay: 0.995,
            steps_per_env: 20,
            buffer_steps: 20,
            epochs: 2,
            mini_batches: 20,
            max_iterations: 120,
            log_interval: 10,
            save_interval: 5,
        }
    }
}

/// Evaluation (docs/recipe.md, "Evaluation"): after the policy's episode, the scripted grasp-and-lift in four
/// equal phases (close, lift, carry, home), the success rule, and the videos.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    /// Environments evaluated at once (-B).
    pub num_envs: usize,
    /// Control steps of the scripted grasp-and-lift, a quarter per phase.
    pub script_steps: usize,
    /// The lift phase raises the hand this much above where the policy left it (m).
    pub lift_height: f32,
    /// The carry phase takes the hand here (m), keeping its orientation.
    pub carry_pos: [f32; 3],
    /// The home phase's hand pose: position (m) and quaternion (w, x, y, z), gripper open.
    pub home_pose: [f32; 7],
    /// Each phase moves the hand's target from the previous phase's to its own over this fraction of
    /// the phase, then holds it (0: jump at once, as the reference does).
    pub ramp: f32,
    /// Success: at the end of the lift phase the box centre is at least this far above its start (m)...
    pub success_height: f32,
    /// ...and between the fingers: it projects onto the segment between the two fingertip pads, at
    /// most this far from it (m).
    pub success_radius: f32,
    /// Frames per second of the videos (`--record`): one frame every 1 / (fps sim.dt) control steps.
    pub video_fps: f32,
    /// The student cameras' views are enlarged this many times in their videos (nearest pixel).
    pub camera_scale: usize,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            num_envs: 10,
            script_steps: 500,
            lift_height: 0.3,
            carry_pos: [0.3, 0.0, 0.4],
            home_pose: [0.2, 0.0, 0.4, 0.0, 1.0, 0.0, 0.0],
            ramp: 0.8,
            success_height: 0.15,
            success_radius: 0.05,
            video_fps: 50.0,
            camera_scale: 4,
        }
    }
}

impl EvalConfig {
    /// Control steps between two video frames.
    pub fn frame_every(&self, dt: f32) -> usize {
        (1.0 / (self.video_fps * dt)).round().max(1.0) as usize
    }
}

/// Damped-least-squares IK of the hand: the per-step action IK and the full solve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IkConfig {
    /// lambda in dq = J^T (J J^T + lambda^2 I)^-1 dx.
    pub damping: f32,
    /// Full solve: iteration cap, and the errors below which it has converged (m, rad).
    pub max_iter: u32,
    pub pos_tol: f32,
    pub rot_tol: f32,
    /// The action's step within the joint ranges: a dof whose target would leave its range stops at
    /// the bound and the hand motion left over is solved again by the other dofs; false: the
    /// reference's step, whose targets only the PD's clamp holds in range.
    pub ranges: bool,
}

impl Default for IkConfig {
    fn default() -> Self {
        Self { damping: 0.01, max_iter: 100, pos_tol: 1e-3, rot_tol: 0.01, ranges: true }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Control step (s).
    pub dt: f32,
    /// Physics substeps per control step.
    pub substeps: u32,
    /// m/s^2, world frame.
    pub gravity: [f32; 3],
    /// Coulomb friction of the ground and of the robot's geoms (a contact takes the larger of its
    /// two geoms', as MuJoCo does).
    pub friction: f32,
    /// Contacts on (the recipe); off leaves only the joint limits (as MuJoCo's `contact` flag disabled).
    pub contacts: bool,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self { dt: 0.01, substeps: 2, gravity: [0.0, 0.0, -9.81], friction: 1.0, contacts: true }
    }
}

/// PD position control, one entry per dof (7 arm joints, then the 2 fingers).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControlConfig {
    /// Position gains (N m/rad or N/m).
    pub kp: Vec<f32>,
    /// Velocity gains (N m s/rad or N s/m).
    pub kv: Vec<f32>,
    /// Symmetric force limits (N m or N).
    pub force_limit: Vec<f32>,
    /// The home pose: joint positions at reset (rad, m).
    pub default_qpos: Vec<f32>,
    /// Action (6: hand delta position, delta rotation) -> metres and radians.
    pub action_scale: f32,
    /// Finger joint targets (m).
    pub gripper_open: f32,
    pub gripper_closed: f32,
}

impl Default for ControlConfig {
    fn default() -> Self {
        Self {
            kp: vec![4500.0, 4500.0, 3500.0, 3500.0, 2000.0, 2000.0, 2000.0, 100.0, 100.0],
            kv: vec![450.0, 450.0, 350.0, 350.0, 200.0, 200.0, 200.0, 10.0, 10.0],
            force_limit: vec![87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0, 100.0, 100.0],
            default_qpos: vec![0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785, 0.04, 0.04],
            action_scale: 0.05,
            gripper_open: 0.04,
            gripper_closed: 0.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// URDF of the arm; none: the built-in Franka Panda. A relative path in a config file is relative to
    /// that file's folder.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub urdf: Option<PathBuf>,
    /// Rotor inertia added to every joint's diagonal of the mass matrix (kg m^2 or kg).
    pub armature: f32,
    /// Viscous joint damping on every joint (N m s/rad or N s/m).
    pub damping: f32,
    /// End-effector link (IK target, Jacobian).
    pub hand: String,
    pub left_finger: String,
    pub right_finger: String,
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            urdf: None,
            armature: 0.1,
            damping: 1.0,
            hand: "hand".into(),
            left_finger: "left_finger".into(),
            right_finger: "right_finger".into(),
        }
    }
}

impl Config {
    /// Reads a TOML file; unknown keys are errors (a typo must not silently fall back to a default).
    /// `robot.urdf` comes back absolute, so a copy of the config (a log folder's) names the same file.
    pub fn load(path: &Path) -> Result<Self> {
        let load = || {
            let text = std::fs::read_to_string(path).with_context(|| format!("cannot read config {}", path.display()))?;
            let mut cfg = Self::from_toml(&text).with_context(|| format!("invalid config {}", path.display()))?;
            if let Some(urdf) = &mut cfg.robot.urdf {
                let beside = path.parent().unwrap_or(Path::new("")).join(&*urdf);
                *urdf = std::path::absolute(&beside).with_context(|| format!("robot.urdf {}", beside.display()))?;
            }
            Ok(cfg)
        };
        load().map_err(InputError::wrap)
    }

    /// The file named by `--config`, else the built-in default.
    pub fn load_or_default(path: Option<&Path>) -> Result<Self> {
        path.map_or_else(|| Ok(Self::default()), Self::load)
    }

    pub fn from_toml(text: &str) -> Result<Self> {
        let cfg: Self = toml::from_str(text)?;
        cfg.check()?;
        Ok(cfg)
    }

    /// Values no simulation can run with.
    pub fn check(&self) -> Result<()> {
        // No number anywhere may be NaN or infinite (TOML has literals for both).
        fn non_finite(v: &toml::Value, key: &str) -> Option<String> {
            match v {
                toml::Value::Float(x) if !x.is_finite() => Some(format!("{key} = {x}")),
                toml::Value::Array(a) => a.iter().enumerate().find_map(|(i, x)| non_finite(x, &format!("{key}[{i}]"))),
                toml::Value::Table(t) => {
                    t.iter().find_map(|(k, x)| non_finite(x, &if key.is_empty() { k.clone() } else { format!("{key}.{k}") }))
                }
                _ => None,
            }
        }
        if let Some(bad) = non_finite(&toml::Value::try_from(self)?, "") {
            bail!("{bad}: every number must be finite");
        }
        let s = &self.sim;
        if !(s.dt > 0.0 && s.dt.is_finite()) || s.substeps == 0 {
            bail!("sim.dt must be > 0 and sim.substeps >= 1 (got {} and {})", s.dt, s.substeps);
        }
        if !(s.friction >= 0.0 && s.friction.is_finite()) {
            bail!("sim.friction must be >= 0 (got {})", s.friction);
        }
        if self.task.max_len(s.dt) == 0 {
            bail!("task.episode_length_s must be at least one control step (sim.dt = {})", s.dt);
        }
        let p = &self.ppo;
        if p.num_envs == 0 || p.max_iterations == 0 || p.steps_per_env == 0 || p.epochs == 0 || p.mini_batches == 0 || p.save_interval == 0
        {
            bail!("ppo.num_envs, max_iterations, steps_per_env, epochs, mini_batches and save_interval must be at least 1");
        }
        if !(p.num_envs * p.steps_per_env).is_multiple_of(p.mini_batches) {
            bail!(
                "ppo.num_envs * ppo.steps_per_env ({}) must divide into ppo.mini_batches ({})",
                p.num_envs * p.steps_per_env,
                p.mini_batches
            );
        }
        if p.schedule != "adaptive" && p.schedule != "fixed" {
            bail!("ppo.schedule must be \"adaptive\" or \"fixed\", not {:?}", p.schedule);
        }
        if p.experiment.is_empty() || p.experiment.contains(['/', '\\']) {
            bail!("ppo.experiment must be a plain folder name, not {:?}", p.experiment);
        }
        let c = &self.control;
        if [c.kv.len(), c.force_limit.len(), c.default_qpos.len()].iter().any(|&l| l != c.kp.len()) {
            bail!(
                "control.kp, kv, force_limit and default_qpos must have one entry per dof (got {}, {}, {}, {})",
                c.kp.len(),
                c.kv.len(),
                c.force_limit.len(),
                c.default_qpos.len()
            );
        }
        if !self.task.box_size.iter().all(|&x| x > 0.0 && x.is_finite()) {
            bail!("task.box_size must be three positive extents (m), got {:?}", self.task.box_size);
        }
        if !(self.task.box_density > 0.0
            && self.task.box_density.is_finite()
            && self.task.box_friction >= 0.0
            && self.task.box_friction.is_finite())
        {
            bail!("task.box_density must be > 0 and task.box_friction >= 0");
        }
        if !(self.task.knock_m >= 0.0 && self.task.knock_deg > 0.0 && self.task.knock_deg <= 90.0) {
            bail!("task.knock_m must be >= 0 and task.knock_deg in (0, 90] (got {} and {})", self.task.knock_m, self.task.knock_deg);
        }
        let r = &self.render;
        let Some(first) = r.cameras.first() else { bail!("render.cameras must hold at least one camera") };
        for (i, cam) in r.cameras.iter().enumerate() {
            cam.check(&format!("render.cameras[{i}]"))?;
            if (cam.width, cam.height) != (first.width, first.height) {
                bail!(
                    "render.cameras must all have one size (they share an image tensor): camera {i} is {} x {}, camera 0 {} x {}",
                    cam.width,
                    cam.height,
                    first.width,
                    first.height
                );
            }
        }
        r.scene_camera.check("render.scene_camera")?;
        let b = &self.bc;
        if b.num_envs == 0
            || b.conv_channels.is_empty()
            || b.conv_channels.contains(&0)
            || b.pool == 0
            || b.fusion == 0
            || b.action_hidden.contains(&0)
            || b.pose_hidden.contains(&0)
        {
            bail!(
                "bc: num_envs must be at least 1, conv_channels nonempty, and every width (conv_channels, pool, fusion, action_hidden, pose_hidden) at least 1"
            );
        }
        if !((0.0..1.0).contains(&b.dropout)
            && b.learning_rate > 0.0
            && b.learning_rate.is_finite()
            && b.max_grad_norm > 0.0
            && b.dagger_threshold >= 0.0
            && (0.0..1.0).contains(&b.ema_decay))
        {
            bail!("bc: dropout and ema_decay must be in [0, 1), learning_rate and max_grad_norm > 0, dagger_threshold >= 0");
        }
        if !(b.pose_weight.is_finite() && b.pose_weight >= 0.0) {
            bail!("bc.pose_weight must be finite and >= 0, got {}", b.pose_weight);
        }
        if [b.steps_per_env, b.buffer_steps, b.epochs, b.mini_batches, b.max_iterations, b.log_interval, b.save_interval].contains(&0) {
            bail!(
                "bc: steps_per_env, buffer_steps, epochs, mini_batches, max_iterations, log_interval and save_interval must be at least 1"
            );
        }
        let first = b.steps_per_env.min(b.buffer_steps) * b.num_envs;
        if first < b.mini_batches {
            bail!(
                "bc: the buffer's first iteration holds {first} samples (min(steps_per_env, buffer_steps) x num_envs), fewer than bc.mini_batches ({}): a mini-batch would be empty",
                b.mini_batches
            );
        }
        let e = &self.eval;
        if e.num_envs == 0 || e.script_steps < 4 || !e.script_steps.is_multiple_of(4) || !(1..=64).contains(&e.camera_scale) {
            bail!("eval.num_envs must be at least 1, eval.script_steps a positive multiple of 4, eval.camera_scale in 1..=64");
        }
        if !(0.0..=1.0).contains(&e.ramp) {
            bail!("eval.ramp must be in [0, 1], got {}", e.ramp);
        }
        let finite = [e.lift_height, e.success_height, e.success_radius, e.video_fps]
            .iter()
            .chain(&e.carry_pos)
            .chain(&e.home_pose)
            .all(|x| x.is_finite());
        let q = &e.home_pose[3..];
        if !finite || e.success_radius <= 0.0 || e.video_fps <= 0.0 || q.iter().map(|x| x * x).sum::<f32>() < 1e-6 {
            bail!(
                "eval: lift_height, carry_pos, home_pose and success_height must be finite, success_radius and video_fps > 0, home_pose's quaternion nonzero"
            );
        }
        let l = r.light_dir;
        let ok = |x: f32| x.is_finite();
        if !(l.iter().all(|&x| ok(x)) && l.iter().any(|&x| x != 0.0) && (0.0..=1.0).contains(&r.ambient)) {
            bail!("render.light_dir must be a finite nonzero direction and render.ambient in [0, 1]");
        }
        if !(r.checker_size > 0.0 && r.far > 0.0 && r.env_spacing >= 0.0 && ok(r.checker_size) && ok(r.far) && ok(r.env_spacing)) {
            bail!("render.checker_size and render.far must be > 0, render.env_spacing >= 0");
        }
        Ok(())
    }

    /// TOML as a person would write it: arrays on one line, and each f32 value as its shortest
    /// decimal (0.1, not the 0.10000000149011612 of its widening to f64), which reads back the same.
    pub fn to_toml(&self) -> String {
        fn shorten(v: &mut toml::Value) {
            match v {
                toml::Value::Float(x) if (*x as f32) as f64 == *x => *x = (*x as f32).to_string().parse().expect("a float's own text"),
                toml::Value::Array(a) => a.iter_mut().for_each(shorten),
                toml::Value::Table(t) => t.iter_mut().for_each(|(_, v)| shorten(v)),
                _ => {}
            }
        }
        let mut value = toml::Value::try_from(self).expect("a Config always serialises");
        shorten(&mut value);
        toml::to_string(&value).expect("a TOML value always serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_file_equals_built_in_defaults() {
        assert_eq!(Config::from_toml(DEFAULT_TOML).unwrap(), Config::default());
    }

    #[test]
    fn urdf_is_relative_to_the_config_file() {
        let dir = std::env::temp_dir().join(format!("grasp-gpu-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("c.toml"), "[robot]\nurdf = \"arms/my.urdf\"\n").unwrap();
        let cfg = Config::load(&dir.join("c.toml")).unwrap();
        assert_eq!(cfg.robot.urdf, Some(std::path::absolute(dir.join("arms/my.urdf")).unwrap()));
        std::fs::write(dir.join("d.toml"), "[robot]\nurdf = \"/abs/my.urdf\"\n").unwrap();
        assert_eq!(Config::load(&dir.join("d.toml")).unwrap().robot.urdf, Some(PathBuf::from("/abs/my.urdf")));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn round_trips_through_toml() {
        let mut c = Config::default();
        c.robot.damping = 2.5;
        c.sim.friction = 0.7;
        c.bc.learning_rate = 1.0 / 3.0;
        let text = c.to_toml();
        assert_eq!(Config::from_toml(&text).unwrap(), c);
        assert!(text.contains("friction = 0.7\n") && text.contains("dt = 0.01\n"), "{text}");
    }

    #[test]
    fn non_finite_numbers_are_errors() {
        for (text, key) in [
            ("[sim]\nfriction = nan\n", "sim.friction"),
            ("[control]\nkp = [1.0, inf]\n", "control.kp[1]"),
            (
                "[[render.cameras]]\npos = [0.0, 0.0, -inf]\nlook_at = [1.0, 0.0, 0.0]\nfovy_deg = 60.0\nwidth = 8\nheight = 8\n",
                "render.cameras[0].pos[2]",
            ),
        ] {
            let err = format!("{:#}", Config::from_toml(text).unwrap_err());
            assert!(err.contains(key) && err.contains("finite"), "{err}");
        }
    }

    #[test]
    fn the_reference_recipe_is_the_default_but_for_its_departures() {
        let cfg = Config::load(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/reference_recipe.toml"))).unwrap();
        let b = &cfg.bc;
        // the reference's stage 2 (docs/recipe.md): 10 environments, a FIFO of 1000 steps, 5 epochs of
        // 10 mini-batches, a pose head a view in metres, the trained weights, no keypoints
        assert_eq!((b.num_envs, b.steps_per_env, b.buffer_steps, b.epochs, b.mini_batches), (10, 24, 1000, 5, 10));
        assert!(!b.keypoints && !b.stereo_pose && !b.pose_scaled && b.ema_decay == 0.0);
        let d = Config::default().bc;
        assert!(d.keypoints && !d.stereo_pose && !d.pose_scaled && d.ema_decay == 0.995, "the default's pose head is the reference's");
        assert_eq!((b.max_iterations, b.save_interval), (300, 50));
        // the reference's stage 1: the box fixed in training, no knocks, the gripper frame 6 cm down
        assert!(!cfg.task.box_free && cfg.task.knock_m == 0.0 && cfg.task.tip_offset == 0.06);
        // and its action IK, whose targets only the PD's clamp holds in the joint ranges, and 300
        // iterations
        let d = Config::default();
        assert!(!cfg.ik.ranges && cfg.ppo.max_iterations == 300 && d.ppo.max_iterations == 250);
        assert!(d.task.box_free && d.task.knock_m == 0.005 && d.task.knock_deg == 5.0 && d.task.tip_offset == 0.045 && d.ik.ranges);
        let mut back = cfg.clone();
        back.bc = d.bc.clone();
        (back.task.box_free, back.task.knock_m, back.task.tip_offset, back.ik.ranges, back.ppo.max_iterations) =
            (d.task.box_free, d.task.knock_m, d.task.tip_offset, d.ik.ranges, d.ppo.max_iterations);
        assert_eq!(back, d, "only [bc], the box in training, the gripper frame, the IK's ranges and stage 1's length depart");
        // configs/student_stereo.toml: the default but for its pose head and pose loss
        let stereo = Config::load(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/student_stereo.toml"))).unwrap();
        assert_eq!(stereo.bc, BcConfig { stereo_pose: true, pose_scaled: true, ..d.bc.clone() });
        assert_eq!(Config { bc: d.bc.clone(), ..stereo }, d);
    }

    #[test]
    fn unknown_key_is_an_error() {
        let err = Config::from_toml("[robot]\ndampng = 1.0\n").unwrap_err();
        assert!(format!("{err:#}").contains("dampng"), "{err:#}");
    }
}
