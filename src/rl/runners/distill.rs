//! Stage 2's loop (docs/recipe.md): the teacher acts on privileged observations, the student on what the
//! cameras see; each environment executes the student's action where it is near the teacher's (DAgger),
//! every step goes into the FIFO buffer, then the student learns from random mini-batches of it. Logs,
//! TensorBoard scalars and checkpoint_<iter>.ckpt files go to the log folder, as in stage 1.
//!
//! Every checkpoint also rewrites buffer.bin, the buffer's experience: `--resume` continues the
//! student, its optimizer and its buffer (a buffer.bin made for another buffer size is left, and the
//! buffer refills).

use super::{Report, agree_stop, event_writer, keep, save_or_stop};
use crate::config::BcConfig;
use crate::rl::algorithms::Bc;
use crate::rl::algorithms::bc::{Ema, dagger, hand_near_box};
use crate::rl::algorithms::optim::permutation;
use crate::rl::checkpoint::{self, Blocks, STUDENT};
use crate::rl::distributed::checksum;
use crate::rl::env::VisionEnv;
use crate::rl::networks::Mlp;
use crate::rl::storage::{Batch, Buffer};
use crate::rl::tensorboard::EventWriter;
use anyhow::{Result, bail};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

/// The JSON header of a student checkpoint: what it was trained for, checked on load.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stage: String,
    pub iteration: usize,
    /// (3 * cameras, H, W) of the images it sees.
    pub image: [usize; 3],
    pub conv_channels: Vec<usize>,
    pub pool: usize,
    /// Absent in checkpoints from before [bc] keypoints: without.
    #[serde(default)]
    pub keypoints: bool,
    /// Absent in checkpoints from before [bc] stereo_pose: a pose head a view.
    #[serde(default)]
    pub stereo_pose: bool,
    pub fusion: usize,
    pub action_hidden: Vec<usize>,
    pub pose_hidden: Vec<usize>,
}

impl Header {
    pub fn new(cfg: &BcConfig, image: [usize; 3], iteration: usize) -> Self {
        Self {
            stage: "bc".into(),
            iteration,
            image,
            conv_channels: cfg.conv_channels.clone(),
            pool: cfg.pool,
            keypoints: cfg.keypoints,
            stereo_pose: cfg.stereo_pose,
            fusion: cfg.fusion,
            action_hidden: cfg.action_hidden.clone(),
            pose_hidden: cfg.pose_hidden.clone(),
        }
    }
}

/// Reads a student checkpoint made for `cfg` and `image`, architecture checked.
pub fn read(path: &Path, cfg: &BcConfig, image: [usize; 3]) -> Result<Blocks<Header>> {
    let b: Blocks<Header> = checkpoint::read_blocks(path)?;
    let want = Header::new(cfg, image, b.header.iteration);
    if b.header != want {
        bail!(
            "{} holds a student for images {:?}, conv {:?}, pool {}, keypoints {}, fusion {}, action head {:?}, pose head {:?} (stereo {}); this configuration asks for images {:?}, conv {:?}, pool {}, keypoints {}, fusion {}, action head {:?}, pose head {:?} (stereo {})",
            path.display(),
            b.header.image,
            b.header.conv_channels,
            b.header.pool,
            b.header.keypoints,
            b.header.fusion,
            b.header.action_hidden,
            b.header.pose_hidden,
            b.header.stereo_pose,
            want.image,
            want.conv_channels,
            want.pool,
            want.keypoints,
            want.fusion,
            want.action_hidden,
            want.pose_hidden,
            want.stereo_pose
        );
    }
    Ok(b)
}

/// Sums over the iterations since the last TensorBoard entry.
#[derive(Default)]
struct Window {
    steps: f32,
    student_steps: f32,
    /// The student's action error against the teacher's on the steps just collected, before they
    /// enter the buffer (summed squared error over the action's dimensions).
    new_error: f32,
    /// The same over the steps with the hand near the box (`NEAR_BOX`), and how many those were.
    near_error: f32,
    near_steps: f32,
    episodes: f32,
    episode_return: f32,
    episode_length: f32,
}

pub struct Distiller<E: VisionEnv> {
    pub env: E,
    pub bc: Bc,
    /// The teacher's actor (its mean action), on the networks' device.
    teacher: Mlp,
    buffer: Buffer,
    pub log_dir: PathBuf,
    pub iteration: usize,
    writer: EventWriter,
    env_device: Device,
    rng: u64,
    window: Window,
    total_time: f64,
    /// Seconds per sample of the updates so far (for the ETA: the update grows with the buffer).
    update_per_sample: f64,
    collect_time: f64,
    /// Set by Ctrl-C: the loop saves a checkpoint and returns after the current iteration.
    pub stop: Arc<AtomicBool>,
}

impl<E: VisionEnv> Distiller<E> {
    pub fn new(env: E, bc: Bc, teacher: Mlp, log_dir: PathBuf, env_device: Device, seed: u64) -> Result<Self> {
        let buffer = Buffer::new(bc.cfg.buffer_steps * env.num_envs(), env.image_shape(), &bc.device);
        let writer = event_writer(&log_dir, &bc.ranks)?;
        Ok(Self {
            env,
            bc,
            teacher,
            buffer,
            log_dir,
            iteration: 0,
            writer,
            env_device,
            rng: seed ^ 0xD1B5_4A32_D192_ED03,
            window: Window::default(),
            total_time: 0.0,
            update_per_sample: 0.0,
            collect_time: 0.0,
            stop: Arc::new(AtomicBool::new(false)),
        })
    }

    /// Bytes the experience buffer holds.
    pub fn buffer_bytes(&self) -> u64 {
        self.buffer.bytes()
    }

    /// Loads the newest checkpoint in the log folder (student, optimizer, iteration) and the buffer
    /// saved with it; returns the checkpoint's path and what became of the buffer, in words.
    pub fn resume(&mut self) -> Result<Option<(PathBuf, String)>> {
        let Some((_, path)) = checkpoint::list(&self.log_dir, STUDENT).pop() else { return Ok(None) };
        let b = read(&path, &self.bc.cfg, self.env.image_shape())?;
        // training continues from the trained weights, the fourth block where the model block is their average
        let (average, trained) = match b.trained {
            Some(trained) => (Some(b.model), trained),
            None => (None, b.model),
        };
        self.bc.model = checkpoint::load_record(&path, self.bc.model.clone(), trained)?;
        checkpoint::load_optimizer(&path, &mut self.bc.opt, b.optim)?;
        self.iteration = b.header.iteration;
        if let Some(ema) = &mut self.bc.ema {
            // an average the checkpoint lacks starts again at the trained weights
            *ema = Ema::new(&self.bc.model, ema.decay);
            if let Some(bytes) = average {
                ema.model = checkpoint::load_record(&path, ema.model.clone(), bytes)?;
                ema.updates = self.iteration * self.bc.cfg.epochs * self.bc.cfg.mini_batches;
            }
        }
        self.rng ^= (self.iteration as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        // The buffer is experience, not state: one that cannot be used costs a refill, not the run.
        let file = self.buffer_file();
        let buffer = match self.buffer.load(&file) {
            Ok((n, it)) => format!("with its buffer ({n} samples, saved at iteration {it})"),
            Err(_) if !file.exists() => format!("the buffer starts empty (no {})", file.display()),
            Err(e) => format!("the buffer starts empty ({e:#})"),
        };
        Ok(Some((path, buffer)))
    }

    /// The buffer's file, beside the checkpoints (one, overwritten at every checkpoint).
    fn buffer_file(&self) -> PathBuf {
        self.log_dir.join("buffer.bin")
    }

    /// Writes checkpoint_<iteration>.ckpt (the student that acts, the optimizer and, where the first
    /// is a moving average, the trained weights), then the buffer.
    pub fn save(&self) -> Result<PathBuf> {
        let path = checkpoint::path(&self.log_dir, STUDENT, self.iteration);
        // rank 0 alone writes, once every rank's student (trained and averaged) is checked to be its
        let ranks = &self.bc.ranks;
        ranks.agree(|| checksum(&self.bc.model) ^ checksum(&self.bc.policy()).rotate_left(1))?;
        if !ranks.is_root() {
            return Ok(path);
        }
        let header = Header::new(&self.bc.cfg, self.env.image_shape(), self.iteration);
        let trained = self.bc.ema.is_some().then(|| self.bc.model.clone());
        checkpoint::write(&path, &header, self.bc.policy(), &self.bc.opt, trained)?;
        self.buffer.save(&self.buffer_file(), self.iteration)?;
        Ok(path)
    }

    /// Resets every environment, then lets the teacher alone act for one episode length. A reset
    /// puts every arm at home and spreads only the episode counters, so without this the
    /// environments would move in step through their first episode: with a buffer as short as an
    /// iteration (many environments, few steps each), every iteration would train on one phase of
    /// the episode only, and a resumed run would start by unlearning the rest. Returns the
    /// teacher's observations.
    pub fn spread(&mut self, log: &mut impl Report) -> Result<Tensor<2>> {
        let nn = self.bc.device.clone();
        let t0 = Instant::now();
        let mut obs = keep(self.env.reset(true)?.policy()?, &nn);
        let steps = self.env.episode_steps();
        for _ in 0..steps {
            let act = self.teacher.forward(obs);
            obs = keep(self.env.step(act.to_device(&self.env_device))?.obs.policy()?, &nn);
        }
        log.note(&format!(
            "spread the environments over their episodes: the teacher acted alone for {steps} steps ({:.1} s)",
            t0.elapsed().as_secs_f64()
        ));
        Ok(obs)
    }

    /// Trains until `until` iterations are done (or Ctrl-C); `log` receives one summary per iteration.
    pub fn learn(&mut self, until: usize, mut log: impl Report) -> Result<()> {
        let nn = self.bc.device.clone();
        let mut obs = self.spread(&mut log)?;
        let start = self.iteration;
        let cfg = self.bc.cfg.clone();
        while self.iteration < until {
            let t0 = Instant::now();
            let student = self.bc.policy();
            let zero = || Tensor::<1>::zeros([1], &nn);
            let (mut used, mut new_error, mut episodes, mut ret, mut len) = (zero(), zero(), zero(), zero(), zero());
            let (mut near_error, mut near_steps) = (zero(), zero());
            for _ in 0..cfg.steps_per_env {
                let v = self.env.vision()?;
                let (images, hand, box_pose) = (keep(v.images, &nn), keep(v.hand, &nn), keep(v.box_pose, &nn));
                let teacher = self.teacher.forward(obs.clone());
                let student_act = student.forward(images.clone(), hand.clone()).action;
                let (act, student_ran, sq) = dagger(student_act, teacher.clone(), cfg.dagger_threshold);
                let near = hand_near_box(hand.clone(), box_pose.clone());
                new_error = new_error + sq.clone().sum();
                near_error = near_error + (sq * near.clone()).sum();
                near_steps = near_steps + near.sum();
                self.buffer.push(Batch { images, hand, box_pose, teacher });
                let step = self.env.step(act.to_device(&self.env_device))?;
                used = used + student_ran.sum();
                let done = keep(step.done, &nn);
                episodes = episodes + done.sum();
                ret = ret + keep(step.episode_return, &nn).sum();
                len = len + keep(step.episode_length, &nn).sum();
                obs = keep(step.obs.policy()?, &nn);
            }
            let read = |t: Tensor<1>| t.into_scalar::<f32>();
            let steps = cfg.steps_per_env * self.env.num_envs();
            let student_steps = read(used);
            let w = &mut self.window;
            w.steps += steps as f32;
            w.student_steps += student_steps;
            w.new_error += read(new_error);
            w.near_error += read(near_error);
            w.near_steps += read(near_steps);
            w.episodes += read(episodes);
            w.episode_return += read(ret);
            w.episode_length += read(len);
            let collection = t0.elapsed().as_secs_f64();

            let t1 = Instant::now();
            let filled = self.buffer.len();
            let batch = filled / cfg.mini_batches;
            let (mut action_loss, mut pose_loss) = (0.0, 0.0);
            for _ in 0..cfg.epochs {
                let perm = permutation(&mut self.rng, filled, &nn);
                for b in 0..cfg.mini_batches {
                    let mb = self.buffer.batch(perm.clone().slice([b * batch..(b + 1) * batch]));
                    let s = self.bc.update(mb.images, mb.hand, mb.box_pose, mb.teacher)?;
                    action_loss += s.action_loss;
                    pose_loss += s.pose_loss;
                }
            }
            let updates = (cfg.epochs * cfg.mini_batches) as f32;
            let (action_loss, pose_loss) = (action_loss / updates, pose_loss / updates);
            let update = t1.elapsed().as_secs_f64();
            self.iteration += 1;
            self.total_time += collection + update;
            self.collect_time += collection;
            let done = (self.iteration - start) as f64;
            let passes = (cfg.epochs * cfg.mini_batches * batch) as f64;
            self.update_per_sample += (update / passes - self.update_per_sample) / done;
            let eta = self.eta(start, until);

            if self.iteration.is_multiple_of(cfg.log_interval) || self.iteration == start + 1 || self.iteration == until {
                let it = self.iteration as i64;
                let w = std::mem::take(&mut self.window);
                let t = &mut self.writer;
                t.scalar("Loss/action", it, action_loss)?;
                t.scalar("Loss/pose", it, pose_loss)?;
                // Loss/action's measure on states the student has not trained on yet: with a small
                // buffer (few box placements) it shows memorising where Loss/action cannot.
                let per_step = |error: f32, steps: f32| error / (steps * self.env.num_actions() as f32);
                t.scalar("Loss/action_new", it, per_step(w.new_error, w.steps))?;
                // Split by where the hand is: the last reach (near) decides the grasp, the approach
                // from home carries most of the teacher's action norm.
                if w.near_steps > 0.0 {
                    t.scalar("Loss/action_new_near", it, per_step(w.near_error, w.near_steps))?;
                }
                if w.near_steps < w.steps {
                    t.scalar("Loss/action_new_far", it, per_step(w.new_error - w.near_error, w.steps - w.near_steps))?;
                }
                t.scalar("Train/near_box_fraction", it, w.near_steps / w.steps)?;
                t.scalar("Loss/total", it, action_loss + cfg.pose_weight * pose_loss)?;
                t.scalar("Loss/learning_rate", it, cfg.learning_rate as f32)?;
                t.scalar("Buffer/size", it, filled as f32)?;
                t.scalar("Perf/collection_time", it, collection as f32)?;
                t.scalar("Perf/update_time", it, update as f32)?;
                // every rank's steps
                t.scalar("Perf/total_fps", it, ((steps * self.bc.ranks.size()) as f64 / (collection + update)) as f32)?;
                t.resident_memory(it)?;
                t.scalar("Train/student_action_fraction", it, w.student_steps / w.steps)?;
                if w.episodes > 0.0 {
                    t.scalar("Train/mean_reward", it, w.episode_return / w.episodes)?;
                    t.scalar("Train/mean_episode_length", it, w.episode_length / w.episodes)?;
                }
                t.flush()?;
            }
            let summary = format!(
                "collect {:.2}s update {:.2}s ({} x {}) | action {:.4} pose {:.4} | student {:.0}% | buffer {}",
                collection,
                update,
                cfg.epochs * cfg.mini_batches,
                batch,
                action_loss,
                pose_loss,
                100.0 * student_steps / steps as f32,
                filled,
            );
            log.iteration(self.iteration, until, &summary, self.total_time, Some(eta));
            agree_stop(&self.stop, &self.bc.ranks);
            if save_or_stop(self.iteration, until, cfg.save_interval, &self.stop, || self.save(), &mut log)? {
                break;
            }
        }
        Ok(())
    }

    /// Seconds left: collection at its mean so far, updates at their time per sample over the
    /// samples still to come (the mini-batches grow until the buffer, empty at `start`, is full).
    fn eta(&self, start: usize, until: usize) -> f64 {
        let c = &self.bc.cfg;
        let per_iter = c.steps_per_env * self.env.num_envs();
        let collect = self.collect_time / (self.iteration - start).max(1) as f64;
        let cap = c.buffer_steps * self.env.num_envs();
        let samples: usize = (self.iteration + 1..=until).map(|k| c.epochs * ((k - start) * per_iter).min(cap)).sum();
        collect * (until - self.iteration) as f64 + samples as f64 * self.update_per_sample
    }
}
