//! The on-policy training loop (rsl_rl's OnPolicyRunner): collect `steps_per_env` steps from every
//! environment, update PPO, log, checkpoint. The networks may live on another device than the
//! environments (Burn's CPU backend when the GPU is a software one): then observations come in and
//! actions go out once per step, the only copies.

use super::{Report, agree_stop, event_writer, keep, save_or_stop};
use crate::rl::algorithms::Ppo;
use crate::rl::algorithms::ppo::UpdateStats;
use crate::rl::checkpoint;
use crate::rl::distributed::checksum;
use crate::rl::env::VecEnv;
use crate::rl::storage::Rollout;
use crate::rl::tensorboard::EventWriter;
use anyhow::{Context, Result};
use burn::module::Module;
use burn::tensor::{Device, Tensor};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

pub struct Runner<E: VecEnv> {
    pub env: E,
    pub ppo: Ppo,
    pub log_dir: PathBuf,
    /// Iterations done so far (the next one logged is `iteration + 1`... as rsl_rl counts from 0).
    pub iteration: usize,
    writer: EventWriter,
    env_device: Device,
    num_obs: usize,
    total_steps: u64,
    total_time: f64,
    /// Set by Ctrl-C: the loop saves a checkpoint and returns after the current iteration.
    pub stop: Arc<AtomicBool>,
}

/// Episode statistics of one iteration, summed on the environment's device.
struct Episodes {
    count: Tensor<1>,
    length: Tensor<1>,
    ret: Tensor<1>,
    terms: Vec<(&'static str, Tensor<1>)>,
}

impl<E: VecEnv> Runner<E> {
    pub fn new(env: E, ppo: Ppo, log_dir: PathBuf, env_device: Device) -> Result<Self> {
        let num_obs = env
            .obs_groups()
            .iter()
            .find(|(g, _)| *g == "policy")
            .map(|(_, n)| *n)
            .context("the environment has no \"policy\" observations")?;
        let writer = event_writer(&log_dir, &ppo.ranks)?;
        Ok(Self {
            env,
            ppo,
            log_dir,
            iteration: 0,
            writer,
            env_device,
            num_obs,
            total_steps: 0,
            total_time: 0.0,
            stop: Arc::new(AtomicBool::new(false)),
        })
    }

    /// Loads the newest checkpoint in the log folder; returns its path.
    pub fn resume(&mut self) -> Result<Option<PathBuf>> {
        let Some((_, path)) = checkpoint::list(&self.log_dir, checkpoint::TEACHER).pop() else { return Ok(None) };
        let h = checkpoint::load(&path, &mut self.ppo, self.num_obs, self.env.num_actions())?;
        self.iteration = h.iteration;
        Ok(Some(path))
    }

    /// Writes model_<iteration>.ckpt (rank 0, once every rank's networks are checked to be its).
    pub fn save(&self) -> Result<PathBuf> {
        let path = checkpoint::path(&self.log_dir, checkpoint::TEACHER, self.iteration);
        self.ppo.ranks.agree(|| checksum(&self.ppo.model))?;
        if self.ppo.ranks.is_root() {
            checkpoint::save(&path, &self.ppo, self.iteration, self.num_obs, self.env.num_actions())?;
        }
        Ok(path)
    }

    /// Trains until `until` iterations are done (or Ctrl-C); `log` receives one summary per iteration.
    pub fn learn(&mut self, until: usize, mut log: impl Report) -> Result<()> {
        let nn = self.ppo.device.clone();
        let obs = self.env.reset(true)?;
        let mut obs = keep(obs.policy()?, &nn);
        let start = self.iteration;
        // The first iteration compiles the shaders (minutes where this machine has not compiled them
        // before): the ETA leaves it out.
        log.note(&format!("iteration {} compiles the shaders first: minutes on a machine's first run, seconds later", start + 1));
        let mut first_s = 0.0;
        while self.iteration < until {
            let t0 = Instant::now();
            let policy = self.ppo.model.valid();
            let mut r = Rollout::default();
            let zero = || Tensor::<1>::zeros([1], &self.env_device);
            let mut ep = Episodes { count: zero(), length: zero(), ret: zero(), terms: Vec::new() };
            for _ in 0..self.ppo.cfg.steps_per_env {
                let act = self.ppo.act(&policy, obs.clone());
                let step = self.env.step(act.actions.clone().to_device(&self.env_device))?;
                let time_out = keep(step.time_out, &nn);
                r.rewards.push(keep(step.reward, &nn) + act.value.clone() * time_out * self.ppo.cfg.gamma);
                r.dones.push(keep(step.done.clone(), &nn));
                ep.count = ep.count + step.done.sum();
                ep.length = ep.length + step.episode_length.sum();
                ep.ret = ep.ret + step.episode_return.sum();
                for (name, t) in step.episode_sums {
                    match ep.terms.iter_mut().find(|(n, _)| *n == name) {
                        Some((_, acc)) => *acc = acc.clone() + t.sum(),
                        None => ep.terms.push((name, t.sum())),
                    }
                }
                r.obs.push(obs);
                r.actions.push(act.actions);
                r.log_probs.push(act.log_prob);
                r.values.push(act.value);
                r.means.push(act.mean);
                obs = keep(step.obs.policy()?, &nn);
            }
            let last_values = policy.value(obs.clone());
            let collection = t0.elapsed().as_secs_f64();
            let t1 = Instant::now();
            let stats = self.ppo.update(&r, last_values);
            let learning = t1.elapsed().as_secs_f64();
            self.iteration += 1;
            // every rank's steps (each steps its share of the environments)
            let steps = (self.ppo.cfg.steps_per_env * self.env.num_envs() * self.ppo.ranks.size()) as u64;
            self.total_steps += steps;
            self.total_time += collection + learning;
            let summary = self.log_iteration(&stats, ep, steps, collection, learning)?;
            let done = self.iteration - start;
            if done == 1 {
                first_s = self.total_time;
            }
            let eta = match done {
                _ if self.iteration == until => Some(0.0),
                1 => None,
                _ => Some((self.total_time - first_s) / (done - 1) as f64 * (until - self.iteration) as f64),
            };
            log.iteration(self.iteration, until, &summary, self.total_time, eta);
            agree_stop(&self.stop, &self.ppo.ranks);
            if save_or_stop(self.iteration, until, self.ppo.cfg.save_interval, &self.stop, || self.save(), &mut log)? {
                break;
            }
        }
        Ok(())
    }

    fn log_iteration(&mut self, s: &UpdateStats, ep: Episodes, steps: u64, collection: f64, learning: f64) -> Result<String> {
        let it = self.iteration as i64;
        let read = |t: Tensor<1>| t.into_scalar::<f32>();
        let count = read(ep.count);
        let std: Vec<f32> = self.ppo.model.std.val().into_data().try_to_vec::<f32>().map_err(|e| anyhow::anyhow!("{e:?}"))?;
        let mean_std = std.iter().sum::<f32>() / std.len() as f32;
        let fps = steps as f64 / (collection + learning);
        let w = &mut self.writer;
        w.scalar("Loss/value_function", it, s.value_loss)?;
        w.scalar("Loss/surrogate", it, s.surrogate_loss)?;
        w.scalar("Loss/entropy", it, s.entropy)?;
        w.scalar("Loss/learning_rate", it, self.ppo.lr as f32)?;
        w.scalar("Loss/kl", it, s.kl)?;
        w.scalar("Policy/mean_noise_std", it, mean_std)?;
        w.scalar("Perf/total_fps", it, fps as f32)?;
        w.scalar("Perf/collection_time", it, collection as f32)?;
        w.scalar("Perf/learning_time", it, learning as f32)?;
        w.resident_memory(it)?;
        let mut episode = String::new();
        if count > 0.0 {
            let (len, ret) = (read(ep.length) / count, read(ep.ret) / count);
            w.scalar("Train/mean_reward", it, ret)?;
            w.scalar("Train/mean_episode_length", it, len)?;
            episode = format!(" | reward {ret:.3} | ep len {len:.0}");
            for (name, t) in ep.terms {
                let v = read(t) / count;
                w.scalar(&format!("Episode/{name}"), it, v)?;
                episode += &format!(" | {name} {v:.3}");
            }
        }
        w.flush()?;
        Ok(format!(
            "{:.0} steps/s | collect {:.2}s learn {:.2}s{} | value {:.4} surrogate {:.4} | std {:.3} | lr {:.1e}",
            fps, collection, learning, episode, s.value_loss, s.surrogate_loss, mean_std, self.ppo.lr,
        ))
    }
}
