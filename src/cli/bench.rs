//! `grasp-gpu bench physics|env|render|ppo|bc|all --envs N --steps K [--json]`: throughput on the GPU.
//! physics: substeps + kinematics + Jacobian, next to the single-thread CPU twin in the same run.
//! env: the grasp task's whole step (action IK, physics, task, kinematics) under random actions
//! drawn by Burn on the device each step; with --policy FILE under a teacher's actions instead (its
//! mean, on the networks' device, observations read back every step as training does): the states
//! training collects, the gripper around the box among them, where random actions rarely go.
//! render: the student's stereo pair of every environment (one frame = both images of one
//! environment), rendered --steps times from a reset scene.
//! ppo: one PPO update of the teacher's actor and critic on one mini-batch of a rollout of --envs
//! (ppo.num_envs) x ppo.steps_per_env random observations (forward, losses, backward, grad-norm clip,
//! Adam, the adaptive learning rate's KL), on the networks' device: one call of the update (epochs x
//! mini-batches of them, as training runs it) after a warm-up call, per mini-batch.
//! bc: one student update (forward, losses, backward, grad-norm clip, Adam) on a mini-batch of
//! --batch samples, on the networks' device (--nn-device), timed --steps times after --warmup; and
//! collection: --envs environments stepped under the teacher's and the student's actions with the
//! student's views rendered every step.
//! all: each of them in turn, at its own default size unless --envs is given.
//! `--repeat R` (physics, env, render): the GPU timings (the whole and each stage) are taken R times
//! and the fastest is reported, as "repeat" says; the CPU twin runs once.
//! `--json` prints one object on stdout (all: one per line): bench, envs, steps, seconds, env_steps_per_s, adapter,
//! backend; for physics cpu_steps, cpu_seconds, cpu_env_steps_per_s, speedup; for env policy (the
//! --policy file, or null), substeps and
//! stages_ms (each stage of the step alone, ms per call); for render frames, frames_per_s, width,
//! height, cameras, triangles; for ppo update_ms, updates, batch, device; for bc update_ms, updates,
//! collect_steps_per_s (seconds: the timed collection), device, batch. A public contract: extend only.

use crate::config::Config;
use crate::rl::env::{VecEnv, VisionEnv};
use crate::sim::Sim;
use crate::task::grasp::GraspEnv;
use crate::twin;
use anyhow::Result;
use burn::tensor::{Distribution, Tensor};
use serde_json::json;
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// What to measure.
    #[arg(value_enum)]
    pub what: What,
    /// Parallel environments (default: 2048; for ppo, ppo.num_envs; for bc, bc.num_envs, 1000).
    #[arg(long)]
    pub envs: Option<usize>,
    /// Timed control steps on the GPU (after --warmup untimed ones).
    #[arg(long, default_value_t = 200)]
    pub steps: usize,
    /// Untimed control steps first (pipelines compile, caches fill).
    #[arg(long, default_value_t = 20)]
    pub warmup: usize,
    /// Wall-clock budget of the CPU twin (s): it runs up to --steps steps, at least one.
    #[arg(long, default_value_t = 2.0)]
    pub cpu_seconds: f64,
    /// physics, env, render: time the steps this many times and report the fastest.
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    /// One JSON object on stdout instead of text.
    #[arg(long)]
    pub json: bool,
    /// bc: samples in the timed mini-batch (the recipe: a tenth of the full buffer of 1000 x 10).
    #[arg(long, default_value_t = 1000)]
    pub batch: usize,
    /// env: a teacher checkpoint (ours or an rsl_rl .pt, of the configuration's [ppo] sizes) acts
    /// instead of random actions; --steps 300 --warmup 0 times whole episodes from a reset.
    #[arg(long)]
    pub policy: Option<std::path::PathBuf>,
    /// ppo, bc, env --policy: where the networks run.
    #[arg(long, value_enum, default_value_t = crate::gpu::NnDevice::Auto)]
    pub nn_device: crate::gpu::NnDevice,
}

#[derive(clap::ValueEnum, Clone, Debug)]
pub enum What {
    Physics,
    Env,
    Render,
    Ppo,
    Bc,
    /// Every benchmark in turn (with --json: one object per line).
    All,
}

pub fn run(cfg: &Config, args: &Args) -> Result<()> {
    if args.envs == Some(0) || args.steps == 0 || args.repeat == 0 {
        return Err(crate::config::InputError::msg("--envs, --steps and --repeat must be at least 1"));
    }
    let one = |what: &What| {
        let n = args.envs.unwrap_or(match what {
            What::Bc => cfg.bc.num_envs,
            What::Ppo => cfg.ppo.num_envs,
            _ => 2048,
        });
        match what {
            What::Physics => physics(cfg, args, n),
            What::Env => env(cfg, args, n),
            What::Render => render(cfg, args, n),
            What::Ppo => ppo(cfg, args, n),
            What::Bc => bc(cfg, args, n),
            What::All => unreachable!("all runs the others"),
        }
    };
    match args.what {
        What::All => [What::Physics, What::Env, What::Render, What::Ppo, What::Bc].iter().try_for_each(one),
        ref what => one(what),
    }
}

/// Times `steps` calls of `f` after `warmup` untimed ones, the GPU finished at both ends (a bar on a
/// terminal meanwhile); with --repeat R, the fastest of R such timings (on a shared machine the
/// slower ones measure the neighbours).
fn timed(gpu: &crate::gpu::Gpu, args: &Args, warmup: usize, steps: usize, mut f: impl FnMut()) -> Result<f64> {
    let bar = super::progress::steps(warmup + steps * args.repeat, "bench");
    for _ in 0..warmup {
        f();
        bar.inc(1);
    }
    let mut best = f64::INFINITY;
    for _ in 0..args.repeat {
        gpu.sync()?;
        let t0 = Instant::now();
        for _ in 0..steps {
            f();
            bar.inc(1);
        }
        gpu.sync()?;
        best = best.min(t0.elapsed().as_secs_f64());
    }
    bar.finish_and_clear();
    Ok(best)
}

fn env(cfg: &Config, args: &Args, n: usize) -> Result<()> {
    let mut env = GraspEnv::new(cfg, n)?;
    let (nn, _) = args.nn_device.pick(env.sim.gpu);
    let teacher = match &args.policy {
        Some(path) => Some(
            crate::rl::checkpoint::load_teacher(path, &cfg.ppo, env.obs_groups()[0].1, env.num_actions(), &nn)
                .map_err(crate::config::InputError::wrap)?
                .actor,
        ),
        None => None,
    };
    let mut obs = env.reset(true)?.policy()?;
    let device = env.sim.gpu.device.clone();
    let random_actions = || Tensor::<2>::random([n, 6], Distribution::Uniform(-1.0, 1.0), &device);
    let mut last = random_actions();
    let seconds = timed(env.sim.gpu, args, args.warmup, args.steps, || {
        last = match &teacher {
            Some(actor) => actor.forward(obs.clone().to_device(&nn)).to_device(&device),
            None => random_actions(),
        };
        obs = env.step(last.clone()).expect("actions have the env's shape").obs.policy().expect("the grasp task has policy observations");
    })?;
    let rate = (n * args.steps) as f64 / seconds;

    // Where the time goes: each part of the step alone, milliseconds per call.
    let (sim, state) = (&env.sim, &env.state);
    let action = sim.gpu.handle(last);
    let k = args.steps.max(1);
    let ms = |f: &mut dyn FnMut()| timed(sim.gpu, args, 1, k, f).map(|s| s * 1e3 / k as f64);
    let stages = [
        ("actions", ms(&mut || drop(sim.gpu.handle(random_actions())))?),
        ("ik", ms(&mut || sim.ik_step(state, &action))?),
        ("dynamics", ms(&mut || sim.dynamics(state))?),
        ("collide", ms(&mut || sim.collide(state))?),
        ("solve", ms(&mut || sim.solve(state))?),
        ("task", ms(&mut || env.task(crate::layout::task::MODE_STEP))?),
    ];
    let adapter = &sim.gpu.adapter;
    if args.json {
        let stages_ms: serde_json::Map<String, serde_json::Value> = stages.iter().map(|(k, v)| (k.to_string(), json!(v))).collect();
        println!(
            "{}",
            json!({"bench": "env", "envs": n, "steps": args.steps, "policy": args.policy.as_ref().map(|p| p.display().to_string()), "seconds": seconds, "env_steps_per_s": rate,
                   "adapter": adapter.name, "backend": format!("{:?}", adapter.backend), "substeps": sim.substeps, "stages_ms": stages_ms, "repeat": args.repeat})
        );
    } else {
        let actions = args.policy.as_ref().map_or("random actions".to_string(), |p| format!("the actions of {}", p.display()));
        println!(
            "grasp env on {} ({:?}): {n} envs x {} steps under {actions} in {seconds:.3} s = {rate:.0} env-steps/s",
            adapter.name, adapter.backend, args.steps
        );
        let list: Vec<String> = stages.iter().map(|(k, v)| format!("{k} {v:.2}")).collect();
        println!("ms per call (dynamics, collide and solve run {} times a step): {}", sim.substeps, list.join(", "));
    }
    Ok(())
}

fn render(cfg: &Config, args: &Args, n: usize) -> Result<()> {
    let (env, renderer) = super::render::reset_scene(cfg, n)?;
    let views = renderer.student(n)?;
    let seconds = timed(env.sim.gpu, args, args.warmup, args.steps, || renderer.render(&env.state, &views))?;
    let frames = n * args.steps;
    let rate = frames as f64 / seconds;
    let [_, ch, h, w] = views.shape;
    let adapter = &env.sim.gpu.adapter;
    if args.json {
        println!(
            "{}",
            json!({"bench": "render", "envs": n, "steps": args.steps, "seconds": seconds, "frames": frames, "frames_per_s": rate,
                   "width": w, "height": h, "cameras": ch / 3, "triangles": renderer.tris.len(),
                   "adapter": adapter.name, "backend": format!("{:?}", adapter.backend), "repeat": args.repeat})
        );
    } else {
        println!(
            "render on {} ({:?}): {} envs x {} frames ({} cameras of {w} x {h}, {} triangles) in {seconds:.3} s = {rate:.0} frames/s",
            adapter.name,
            adapter.backend,
            n,
            args.steps,
            ch / 3,
            renderer.tris.len()
        );
    }
    Ok(())
}

fn ppo(cfg: &Config, args: &Args, n: usize) -> Result<()> {
    use crate::layout::task::N_OBS;
    use crate::rl::algorithms::Ppo;
    use crate::rl::storage::Rollout;
    use burn::module::Module;
    let gpu = crate::gpu::Gpu::get()?;
    let (nn, on_cpu) = args.nn_device.pick(gpu);
    nn.seed(cfg.task.seed as u64);
    let c = &cfg.ppo;
    let mut ppo = Ppo::new(c, N_OBS, 6, &nn, cfg.task.seed as u64);
    // A rollout as training collects it, on random observations and rewards.
    let (mut r, policy) = (Rollout::default(), ppo.model.valid());
    let random = |shape: [usize; 2]| Tensor::<2>::random(shape, Distribution::Uniform(-1.0, 1.0), &nn);
    for _ in 0..c.steps_per_env {
        let obs = random([n, N_OBS]);
        let act = ppo.act(&policy, obs.clone());
        r.rewards.push(random([n, 1]).squeeze_dim(1));
        r.dones.push(Tensor::<1>::zeros([n], &nn));
        r.obs.push(obs);
        r.actions.push(act.actions);
        r.log_probs.push(act.log_prob);
        r.values.push(act.value);
        r.means.push(act.mean);
    }
    let last = policy.value(random([n, N_OBS]));
    let sync = || nn.sync().map_err(|e| anyhow::anyhow!("{e:?}"));
    if args.warmup > 0 {
        ppo.update(&r, last.clone());
    }
    sync()?;
    let t0 = Instant::now();
    ppo.update(&r, last);
    sync()?;
    let updates = c.epochs * c.mini_batches;
    let update_ms = t0.elapsed().as_secs_f64() * 1e3 / updates as f64;
    let (batch, device) = (n * c.steps_per_env / c.mini_batches, if on_cpu { "cpu" } else { "gpu" });
    if args.json {
        println!(
            "{}",
            json!({"bench": "ppo", "update_ms": update_ms, "updates": updates, "batch": batch, "device": device, "envs": n, "adapter": gpu.adapter.name})
        );
    } else {
        println!(
            "ppo update on the {device} ({}): {update_ms:.1} ms per mini-batch of {batch} samples (mean of {updates}: actor {:?}, critic {:?})",
            if on_cpu { "Burn flex" } else { gpu.adapter.name.as_str() },
            c.actor_hidden,
            c.critic_hidden
        );
    }
    Ok(())
}

fn bc(cfg: &Config, args: &Args, n: usize) -> Result<()> {
    use crate::rl::algorithms::Bc;
    use crate::rl::algorithms::bc::dagger;
    use crate::rl::networks::ActorCritic;
    use burn::module::Module;
    if args.batch == 0 {
        return Err(crate::config::InputError::msg("--batch must be at least 1"));
    }
    let mut env = crate::task::stereo::StereoGrasp::new(cfg, n)?;
    let gpu = env.env.sim.gpu;
    let (nn, on_cpu) = args.nn_device.pick(gpu);
    let [ch, h, w] = env.image_shape();
    let mut student = Bc::new(cfg, &nn);
    let b = args.batch;
    let r = |shape: [usize; 2]| Tensor::<2>::random(shape, Distribution::Uniform(-1.0, 1.0), &nn);
    let images = Tensor::<4>::random([b, ch, h, w], Distribution::Uniform(0.0, 1.0), &nn);
    let (hand, box_pose, teacher) = (r([b, 7]), r([b, 7]), r([b, 6]));
    let sync = || nn.sync().map_err(|e| anyhow::anyhow!("{e:?}"));
    let (warm, updates) = (args.warmup.min(1), args.steps.min(10));
    let bar = super::progress::steps(warm + updates, "bc");
    for _ in 0..warm {
        student.update(images.clone(), hand.clone(), box_pose.clone(), teacher.clone())?;
        bar.inc(1);
    }
    sync()?;
    // Each update waits for the device after its forward pass and losses, to time them: the rest
    // is the backward pass, the clip and Adam.
    student.profile = true;
    let (t0, mut forward_s) = (Instant::now(), 0.0);
    for _ in 0..updates {
        forward_s += student.update(images.clone(), hand.clone(), box_pose.clone(), teacher.clone())?.forward_s.unwrap_or(0.0);
        bar.inc(1);
    }
    sync()?;
    let update_ms = t0.elapsed().as_secs_f64() * 1e3 / updates as f64;
    let forward_ms = forward_s * 1e3 / updates as f64;
    bar.finish_and_clear();

    // Collection, as train --stage bc steps: the views rendered and the hand pose read (VisionEnv),
    // the teacher (an untrained actor of the config's shape: the cost is the same) and the student
    // act, DAgger picks, the environments step.
    let p = &cfg.ppo;
    let actor = ActorCritic::new(env.obs_groups()[0].1, env.num_actions(), &p.actor_hidden, &p.critic_hidden, p.init_std, &nn).actor;
    let net = student.model.valid();
    let mut obs = env.reset(false)?.policy()?;
    let mut step = || -> Result<()> {
        let v = env.vision()?;
        let (act, _, _) = dagger(
            net.forward(v.images.to_device(&nn), v.hand.to_device(&nn)).action,
            actor.forward(obs.clone().to_device(&nn)),
            cfg.bc.dagger_threshold,
        );
        obs = env.step(act.to_device(&gpu.device))?.obs.policy()?;
        Ok(())
    };
    for _ in 0..args.warmup {
        step()?;
    }
    gpu.sync()?;
    let t0 = Instant::now();
    for _ in 0..args.steps {
        step()?;
    }
    gpu.sync()?;
    let seconds = t0.elapsed().as_secs_f64();
    let collect = args.steps as f64 / seconds;
    let device = if on_cpu { "cpu (Burn flex)".to_string() } else { format!("gpu ({})", gpu.adapter.name) };
    if args.json {
        println!(
            "{}",
            json!({"bench": "bc", "envs": n, "steps": args.steps, "seconds": seconds, "update_ms": update_ms, "forward_ms": forward_ms, "updates": updates, "collect_steps_per_s": collect,
                   "device": device, "batch": b, "adapter": gpu.adapter.name, "backend": format!("{:?}", gpu.adapter.backend)})
        );
    } else {
        println!(
            "student update on {device}: {update_ms:.0} ms per {b}-sample mini-batch (mean of {updates}; forward and losses {forward_ms:.0} ms, backward, clip and Adam {:.0} ms); collection at {n} envs with rendering: {collect:.1} steps/s",
            update_ms - forward_ms
        );
    }
    Ok(())
}

fn physics(cfg: &Config, args: &Args, n: usize) -> Result<()> {
    let sim = Sim::new(cfg)?;
    // The home pose, each environment driven towards its own nearby target.
    let qpos = cfg.control.default_qpos.repeat(n);
    let ctrl = crate::sim::bench_targets(&qpos);
    let state = sim.state(n)?;
    state.set_qpos(sim.gpu, &qpos);
    state.set_ctrl(sim.gpu, &ctrl);
    let seconds = timed(sim.gpu, args, args.warmup, args.steps, || sim.step(&state))?;

    let (cpu_steps, cpu_seconds) = cpu_twin(&sim, &qpos, &ctrl, args.steps, Duration::from_secs_f64(args.cpu_seconds));
    let rate = (n * args.steps) as f64 / seconds;
    let cpu_rate = (n * cpu_steps) as f64 / cpu_seconds;
    let adapter = &sim.gpu.adapter;
    if args.json {
        println!(
            "{}",
            json!({
                "bench": "physics", "envs": n, "steps": args.steps, "seconds": seconds, "env_steps_per_s": rate,
                "adapter": adapter.name, "backend": format!("{:?}", adapter.backend),
                "cpu_steps": cpu_steps, "cpu_seconds": cpu_seconds, "cpu_env_steps_per_s": cpu_rate, "speedup": rate / cpu_rate,
                "repeat": args.repeat,
            })
        );
    } else {
        println!(
            "physics on {} ({:?}): {n} envs x {} steps in {seconds:.3} s = {rate:.0} env-steps/s",
            adapter.name, adapter.backend, args.steps
        );
        println!(
            "CPU twin, 1 thread: {n} envs x {cpu_steps} steps in {cpu_seconds:.3} s = {cpu_rate:.0} env-steps/s; GPU/CPU = {:.1}x",
            rate / cpu_rate
        );
    }
    Ok(())
}

/// The same control steps through the CPU twins, until `budget` or `max_steps`.
fn cpu_twin(sim: &Sim, qpos: &[f32], ctrl: &[f32], max_steps: usize, budget: Duration) -> (usize, f64) {
    let m = &sim.model;
    let (n, nb, nv) = (qpos.len() / m.nq, m.n_body(), m.nv);
    let mut p = twin::physics::Physics::new(m, sim.free_box, n);
    p.qpos.copy_from_slice(qpos);
    p.ctrl.copy_from_slice(ctrl);
    let geoms = m.moving_collision_geoms();
    let (mut xpos, mut xquat, mut jac) = (vec![0.0; n * nb * 3], vec![0.0; n * nb * 4], vec![0.0; n * 6 * nv]);
    let t0 = Instant::now();
    let mut steps = 0;
    while steps < max_steps && (steps == 0 || t0.elapsed() < budget) {
        for _ in 0..sim.substeps {
            p.substep(m, &geoms, &sim.opt, sim.contacts);
        }
        twin::kinematics::kinematics(&m.bodies, m.nq, &p.qpos, &mut xpos, &mut xquat);
        twin::jacobian::jacobian(&m.bodies, nv, m.hand, &xpos, &xquat, &mut jac);
        steps += 1;
    }
    (steps, t0.elapsed().as_secs_f64())
}
