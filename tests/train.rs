//! PPO on a fast toy environment (brax's idea): it must learn within a few iterations; TensorBoard
//! must read the events; checkpoints must round-trip and refuse another architecture.

mod common;

use anyhow::Result;
use burn::module::Module;
use burn::tensor::{Device, Distribution, Tensor};
use grasp_gpu::config::PpoConfig;
use grasp_gpu::rl::algorithms::Ppo;
use grasp_gpu::rl::checkpoint;
use grasp_gpu::rl::env::{Observations, Step, VecEnv};
use grasp_gpu::rl::runners::Runner;
use std::path::PathBuf;

/// Each step shows a random target in [-1, 1]^2; the reward is 1 - |action - target|^2 / 4.
/// Episodes last 8 steps. A policy that copies the observation earns ~1 per step.
struct Fast {
    n: usize,
    t: usize,
    target: Tensor<2>,
    dev: Device,
}

impl Fast {
    fn new(n: usize) -> Self {
        let dev = Device::flex();
        Self { n, t: 0, target: Tensor::zeros([n, 2], &dev), dev }
    }
    fn obs(&self) -> Observations {
        Observations(vec![("policy", self.target.clone())])
    }
}

impl VecEnv for Fast {
    fn num_envs(&self) -> usize {
        self.n
    }
    fn num_actions(&self) -> usize {
        2
    }
    fn obs_groups(&self) -> Vec<(&'static str, usize)> {
        vec![("policy", 2)]
    }
    fn episode_steps(&self) -> usize {
        8
    }
    fn reset(&mut self, _: bool) -> Result<Observations> {
        self.target = Tensor::random([self.n, 2], Distribution::Uniform(-1.0, 1.0), &self.dev);
        Ok(self.obs())
    }
    fn step(&mut self, actions: Tensor<2>) -> Result<Step> {
        let reward = (actions - self.target.clone()).square().sum_dim(1).squeeze_dim::<1>(1) * (-0.25) + 1.0;
        self.t += 1;
        let end = self.t.is_multiple_of(self.episode_steps());
        let flag = Tensor::<1>::ones([self.n], &self.dev) * if end { 1.0 } else { 0.0 };
        self.target = Tensor::random([self.n, 2], Distribution::Uniform(-1.0, 1.0), &self.dev);
        Ok(Step {
            obs: self.obs(),
            reward: reward.clone(),
            done: flag.clone(),
            time_out: flag.clone(),
            episode_length: flag.clone() * 8.0,
            episode_return: flag.clone() * reward.clone(),
            episode_sums: vec![("last_reward", flag * reward)],
        })
    }
}

fn cfg() -> PpoConfig {
    PpoConfig {
        num_envs: 64,
        steps_per_env: 16,
        actor_hidden: vec![32, 32],
        critic_hidden: vec![32, 32],
        learning_rate: 1e-3,
        save_interval: 1000,
        ..PpoConfig::default()
    }
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("grasp-gpu-train-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Mean reward per step of the deterministic policy (the mean action) on fresh targets.
fn greedy_reward(ppo: &Ppo) -> f32 {
    let dev = Device::flex();
    let target = Tensor::<2>::random([512, 2], Distribution::Uniform(-1.0, 1.0), &dev);
    let (mean, _) = ppo.model.valid().policy(target.clone());
    ((mean - target).square().sum_dim(1) * (-0.25) + 1.0).mean().into_scalar::<f32>()
}

#[test]
fn ppo_learns_the_fast_env_and_tensorboard_reads_its_events() {
    let dev = Device::flex();
    dev.seed(3);
    let ppo = Ppo::new(&cfg(), 2, 2, &dev, 3);
    let before = greedy_reward(&ppo);
    let dir = tmp("fast");
    let mut runner = Runner::new(Fast::new(64), ppo, dir.clone(), dev).unwrap();
    let mut lines = Vec::new();
    runner.learn(40, |l: &str| lines.push(l.to_string())).unwrap();
    let after = greedy_reward(&runner.ppo);
    eprintln!("fast env: greedy reward {before:.3} -> {after:.3} in 40 iterations");
    assert!(after > 0.97 && after > before + 0.1, "PPO did not learn: {before} -> {after}");
    assert!(lines.iter().any(|l| l.contains("40/40")), "{lines:?}");
    assert!(checkpoint::path(&dir, checkpoint::TEACHER, 40).exists(), "a checkpoint at the end");

    // TensorBoard itself reads the event file back (where it is installed: .ci/run installs it)
    let script = format!(
        "import sys\ntry:\n    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator\nexcept ImportError:\n    print('no tensorboard'); sys.exit(0)\nacc = EventAccumulator({:?}); acc.Reload()\ns = acc.Scalars('Train/mean_reward')\nprint(len(s), s[-1].step, s[-1].value)\n",
        dir.to_str().unwrap()
    );
    let out = std::process::Command::new("python3").arg("-c").arg(&script).output();
    match out {
        Ok(o) if o.status.success() => {
            let text = String::from_utf8_lossy(&o.stdout);
            eprintln!("tensorboard: {text}");
            if text.contains("no tensorboard") {
                common::missing("TensorBoard", "pip install tensorboard");
            } else {
                let f: Vec<&str> = text.split_whitespace().collect();
                assert_eq!((f[0], f[1]), ("40", "40"), "{text}");
                assert!(f[2].parse::<f32>().unwrap() > 0.9, "{text}");
            }
        }
        Ok(o) => panic!("tensorboard could not read the events: {}", String::from_utf8_lossy(&o.stderr)),
        Err(_) => common::missing("python3, TensorBoard's host", "apt-get install python3"),
    }
}

#[test]
fn checkpoints_round_trip_and_refuse_another_architecture() {
    let dev = Device::flex();
    let mut a = Ppo::new(&cfg(), 2, 2, &dev, 1);
    a.lr = 0.00123;
    let dir = tmp("ckpt");
    std::fs::create_dir_all(&dir).unwrap();
    let path = checkpoint::path(&dir, checkpoint::TEACHER, 7);
    checkpoint::save(&path, &a, 7, 2, 2).unwrap();
    assert!(!path.with_extension("partial").exists());

    let mut b = Ppo::new(&cfg(), 2, 2, &dev, 2);
    let h = checkpoint::load(&path, &mut b, 2, 2).unwrap();
    assert_eq!((h.iteration, b.lr), (7, 0.00123));
    let x = Tensor::<2>::ones([3, 2], &dev);
    let out = |p: &Ppo| p.model.valid().policy(x.clone()).0.into_data().try_to_vec::<f32>().unwrap();
    assert_eq!(out(&a), out(&b), "the loaded networks act as the saved ones");
    assert_eq!(checkpoint::list(&dir, checkpoint::TEACHER).last().unwrap().0, 7);

    let other = PpoConfig { actor_hidden: vec![16], ..cfg() };
    let mut c = Ppo::new(&other, 2, 2, &dev, 1);
    let err = format!("{:#}", checkpoint::load(&path, &mut c, 2, 2).unwrap_err());
    assert!(err.contains("actor [32, 32]") && err.contains("[16]"), "{err}");
}

#[test]
fn ppo_also_trains_with_the_networks_on_the_gpu_device() {
    // The other --nn-device path: networks on the simulator's own wgpu device (here lavapipe).
    let dev = grasp_gpu::gpu::Gpu::get().unwrap().device.clone();
    let c = PpoConfig {
        num_envs: 16,
        steps_per_env: 4,
        mini_batches: 2,
        epochs: 2,
        actor_hidden: vec![8],
        critic_hidden: vec![8],
        save_interval: 1000,
        ..cfg()
    };
    let ppo = Ppo::new(&c, 2, 2, &dev, 5);
    let mut runner = Runner::new(Fast::new(16), ppo, tmp("gpu"), Device::flex()).unwrap();
    let mut lines = Vec::new();
    runner.learn(2, |l: &str| lines.push(l.to_string())).unwrap();
    assert!(lines.iter().any(|l| l.contains("2/2")), "{lines:?}");
    let std = runner.ppo.model.std.val();
    assert_eq!(std.device(), dev, "the networks stayed on the GPU device");
    assert!(std.into_data().try_to_vec::<f32>().unwrap().iter().all(|s| s.is_finite()));
}
