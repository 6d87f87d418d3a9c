//! The grasp task on the GPU: against its CPU twin, analytic reward and observation, the reset
//! distribution, non-finite recovery, and reproducibility from the seed.

mod common;

use burn::tensor::{Tensor, TensorData};
use common::{Rng, max_abs_diff, random_qpos};
use grasp_gpu::config::Config;
use grasp_gpu::layout::task::{Episode, MODE_STEP, N_OBS};
use grasp_gpu::rl::env::VecEnv;
use grasp_gpu::task::grasp::GraspEnv;
use grasp_gpu::twin;

/// The default task: the box free, an episode ended by a knock of 5 mm or 5 degrees.
fn env(n: usize, seed: u32) -> GraspEnv {
    let mut cfg = Config::default();
    cfg.task.seed = seed;
    GraspEnv::new(&cfg, n).unwrap()
}

/// The reference's training: the box fixed where reset put it, no knocks.
fn fixed_env(n: usize, seed: u32) -> GraspEnv {
    let mut cfg = Config::default();
    (cfg.task.seed, cfg.task.box_free) = (seed, false);
    GraspEnv::new(&cfg, n).unwrap()
}

/// Where the reset that `resets` counts placed environment `env`'s box (x, y): the shader's draws.
fn reset_xy(e: &GraspEnv, env: usize, resets: u32) -> [f32; 2] {
    let c = (resets.max(1) - 1) * grasp_gpu::layout::task::DRAWS_PER_RESET;
    let o = &e.opt;
    std::array::from_fn(|k| o.box_lo[k] + (o.box_hi[k] - o.box_lo[k]) * twin::rng::rand01(o.seed, env as u32, c + k as u32))
}

fn read(e: &GraspEnv, h: &cubecl::server::Handle) -> Vec<f32> {
    e.sim.gpu.read(h).unwrap()
}

#[test]
fn task_stage_matches_cpu_twin_on_random_states() {
    twin_matches(&fixed_env(1024, 3));
}

/// The same with the box free and knocks ending episodes (the default): a third of the boxes lie
/// near where their reset put them (up to twice the knock rule's distance off, tipped up to twice
/// its angle), so that some are knocked and some not.
#[test]
fn task_stage_matches_cpu_twin_with_knocks() {
    twin_matches(&env(1024, 3));
}

fn twin_matches(e: &GraspEnv) {
    let n = e.state.n_env;
    e.reset_all(false);
    let (gpu, m, s) = (e.sim.gpu, &e.sim.model, &e.state);
    let mut rng = Rng(9);
    // twice the knock rule's distance and angle, so that about a quarter of these boxes stay within
    // both (a fixed box has no rule: 2 cm and 20 degrees)
    let (far, tip) = match e.opt.knock_m > 0.0 {
        true => (2.0 * e.opt.knock_m, 2.0 * e.opt.knock_cos.acos()),
        false => (0.02, 20f32.to_radians()),
    };
    // random arm states, box poses, and counters: some episodes time out this step, a few states are NaN
    let mut qpos = random_qpos(m, n, 4);
    let mut qvel: Vec<f32> = (0..n * m.nv).map(|_| rng.uniform(-1.0, 1.0)).collect();
    let mut episode: Vec<Episode> = (0..n)
        .map(|i| Episode { len: if i % 7 == 0 { 300 } else { i as u32 % 300 }, resets: i as u32 % 5, sum: rng.uniform(0.0, 2.0), pad0: 0 })
        .collect();
    let mut box_pose: Vec<f32> = (0..n)
        .flat_map(|i| {
            if i % 3 == 0 {
                let [x, y] = reset_xy(e, i, episode[i].resets);
                let (r, dir, tilt) = (rng.uniform(0.0, far), rng.uniform(-3.2, 3.2), rng.uniform(0.0, tip));
                let q = twin::math::quat_mul(twin::math::quat_axis_angle([1.0, 0.0, 0.0], tilt), [0.0, 1.0, 0.0, 0.0]);
                [x + r * dir.cos(), y + r * dir.sin(), 0.025, q[0], q[1], q[2], q[3]]
            } else {
                let q = common::random_quat(&mut rng);
                [rng.uniform(0.2, 0.6), rng.uniform(-0.25, 0.25), 0.025, q[0], q[1], q[2], q[3]]
            }
        })
        .collect();
    qvel[10 * m.nv + 3] = f32::NAN;
    qpos[20 * m.nq] = f32::INFINITY;
    box_pose[30 * 7 + 4] = f32::NAN;
    gpu.write(&s.qpos, &qpos);
    gpu.write(&s.qvel, &qvel);
    gpu.write(&s.box_pose, &box_pose);
    gpu.write(&e.episode, &episode);
    // a moving box (as when it is free): reset stops it
    let mut box_vel: Vec<f32> = (0..n * 6).map(|_| rng.uniform(-1.0, 1.0)).collect();
    gpu.write(&s.box_vel, &box_vel);
    let mut ctrl: Vec<f32> = read(e, &s.ctrl);
    for h in [&e.obs, &e.reward, &e.done, &e.time_out, &e.final_sum, &e.final_len] {
        let len = read(e, h).len();
        gpu.write(h, &vec![f32::NAN; len]);
    }
    e.task(MODE_STEP);

    let (mut obs, mut reward, mut done, mut tout, mut fsum, mut flen) =
        (vec![0.0; n * N_OBS], vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut nonfinite = 0;
    let home = Config::default().control.default_qpos;
    let opt = grasp_gpu::layout::task::TaskOpt { mode: MODE_STEP, ..e.opt };
    twin::grasp_task::grasp_task(
        &m.bodies,
        m.nq,
        &opt,
        &home,
        twin::grasp_task::Buffers {
            qpos: &mut qpos,
            qvel: &mut qvel,
            ctrl: &mut ctrl,
            box_pose: &mut box_pose,
            episode: &mut episode,
            obs: &mut obs,
            reward: &mut reward,
            done: &mut done,
            time_out: &mut tout,
            final_sum: &mut fsum,
            final_len: &mut flen,
            nonfinite: &mut nonfinite,
            box_vel: &mut box_vel,
        },
    );
    assert_eq!(e.nonfinite_count().unwrap(), 3);
    assert_eq!(nonfinite, 3);
    // exact: flags, counters, reset states (copies and the same integer hash)
    assert_eq!(read(e, &e.done), done);
    assert_eq!(read(e, &e.time_out), tout);
    assert_eq!(read(e, &e.final_len), flen);
    assert_eq!(
        gpu.read::<Episode>(&e.episode).unwrap().iter().map(|p| (p.len, p.resets)).collect::<Vec<_>>(),
        episode.iter().map(|p| (p.len, p.resets)).collect::<Vec<_>>()
    );
    assert!(done.iter().filter(|&&d| d == 1.0).count() > n / 10, "some episodes must end");
    if e.opt.knock_m > 0.0 {
        let near: Vec<f32> = (0..n).step_by(3).filter(|i| i % 7 != 0).map(|i| done[i]).collect();
        let knocked = near.iter().filter(|&&d| d == 1.0).count();
        assert!(knocked > near.len() / 5 && knocked < near.len() * 4 / 5, "{knocked} of {} near boxes knocked", near.len());
    }
    // f32 formulas with transcendental functions: a few ulps apart
    let close = |name: &str, a: &[f32], b: &[f32], tol: f32| {
        let d = max_abs_diff(a, b);
        assert!(d <= tol, "{name}: {d:e}");
    };
    close("reward", &read(e, &e.reward), &reward, 1e-7);
    close("final_sum", &read(e, &e.final_sum), &fsum, 1e-5);
    close("obs", &read(e, &e.obs), &obs, 1e-5);
    close("qpos", &read(e, &s.qpos), &qpos, 0.0);
    close("qvel", &read(e, &s.qvel), &qvel, 0.0);
    close("ctrl", &read(e, &s.ctrl), &ctrl, 0.0);
    close("box_pose", &read(e, &s.box_pose), &box_pose, 1e-6);
    close("box_vel", &read(e, &s.box_vel), &box_vel, 0.0);
    assert!(
        (0..n).all(|i| (done[i] == 1.0) == box_vel[i * 6..i * 6 + 6].iter().all(|&v| v == 0.0)),
        "reset zeroes exactly the ended episodes' box velocities"
    );
    for i in [10, 20, 30] {
        assert_eq!((done[i], tout[i], reward[i]), (1.0, 0.0, 0.0), "non-finite env {i}");
    }
}

#[test]
fn reward_is_dt_when_the_frames_coincide_and_obs_starts_with_finger_minus_box() {
    let n = 8;
    // the box fixed: it is placed far from where its reset put it, which would be a knock
    let e = fixed_env(n, 1);
    e.reset_all(false);
    let (gpu, m, s) = (e.sim.gpu, &e.sim.model, &e.state);
    let qpos = random_qpos(m, n, 8);
    gpu.write(&s.qpos, &qpos);
    // the box placed exactly on each environment's gripper frame
    let mut t = twin::tree::Tree::new(&m.bodies, m.nq);
    let box_pose: Vec<f32> = qpos
        .chunks(m.nq)
        .flat_map(|q| {
            t.q.copy_from_slice(q);
            t.fk(&m.bodies);
            let (l, r) = (t.xp[m.left_finger], t.xp[m.right_finger]);
            let g = t.xr[m.left_finger];
            [0.5 * (l[0] + r[0]), 0.5 * (l[1] + r[1]), 0.5 * (l[2] + r[2]) - e.opt.tip_offset, g[0], g[1], g[2], g[3]]
        })
        .collect();
    gpu.write(&s.box_pose, &box_pose);
    e.task(MODE_STEP);
    e.sim.kinematics(s);
    let reward = read(&e, &e.reward);
    for r in &reward {
        // the GPU's own FK against the CPU's leaves the frames ~1e-6 m apart: exp(-1e-5) of dt
        assert!((r - e.opt.dt).abs() < 1e-7, "reward {r} != dt {}", e.opt.dt);
    }
    let (obs, xpos, bp) = (read(&e, &e.obs), read(&e, &s.xpos), read(&e, &s.box_pose));
    let nb = m.n_body();
    for i in 0..n {
        for k in 0..3 {
            let fp = 0.5 * (xpos[(i * nb + m.left_finger) * 3 + k] + xpos[(i * nb + m.right_finger) * 3 + k]);
            assert_eq!(obs[i * N_OBS + k], fp - bp[i * 7 + k], "env {i} axis {k}");
        }
    }
}

#[test]
fn ten_thousand_resets_fill_the_reset_ranges() {
    let n = 10_000;
    let e = env(n, 1);
    e.reset_all(false);
    let bp = read(&e, &e.state.box_pose);
    let cfg = Config::default().task;
    let (mut xs, mut ys, mut yaws) = (Vec::new(), Vec::new(), Vec::new());
    for p in bp.chunks(7) {
        xs.push(p[0]);
        ys.push(p[1]);
        assert_eq!(p[2], 0.025);
        let norm = (p[3] * p[3] + p[4] * p[4] + p[5] * p[5] + p[6] * p[6]).sqrt();
        assert!((norm - 1.0).abs() < 1e-6, "quaternion norm {norm}");
        // q_yaw * q_down = (0, cos(yaw/2), sin(yaw/2), 0)
        assert!(p[3].abs() < 1e-7 && p[6].abs() < 1e-7, "not face down: {p:?}");
        yaws.push(2.0 * p[5].atan2(p[4]));
    }
    for (name, v, [lo, hi]) in [("x", &xs, cfg.box_x), ("y", &ys, cfg.box_y), ("yaw", &yaws, cfg.box_yaw)] {
        let w = hi - lo;
        let (min, max) = v.iter().fold((f32::MAX, f32::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        let mean = v.iter().sum::<f32>() / v.len() as f32;
        assert!(min >= lo && max <= hi, "{name} outside [{lo}, {hi}]: {min}..{max}");
        assert!(min - lo < 0.01 * w && hi - max < 0.01 * w, "{name} does not fill its range: {min}..{max}");
        assert!((mean - 0.5 * (lo + hi)).abs() < 0.02 * w, "{name} mean {mean}");
    }
}

/// A box moved 2 cm in the table's plane, or tipped by 20 degrees, ends its episode as done without
/// a time-out; one moved half the rule's distance (2.5 mm by default), or raised 2 cm, does not; a
/// fixed box (the reference's) never does.
#[test]
fn a_knocked_box_ends_the_episode_without_a_time_out() {
    let n = 6;
    for (free, want) in [(true, [0.0, 1.0, 1.0, 0.0, 0.0, 1.0]), (false, [0.0; 6])] {
        let e = if free { env(n, 4) } else { fixed_env(n, 4) };
        e.reset_all(false);
        let (gpu, s) = (e.sim.gpu, &e.state);
        let mut pose = read(&e, &s.box_pose);
        let tip = twin::math::quat_mul(twin::math::quat_axis_angle([0.0, 1.0, 0.0], 20f32.to_radians()), [0.0, 1.0, 0.0, 0.0]);
        pose[7] += 0.02; // env 1: 2 cm along x
        pose[2 * 7 + 3..2 * 7 + 7].copy_from_slice(&tip); // env 2: tipped
        pose[3 * 7 + 1] -= 0.5 * Config::default().task.knock_m; // env 3: half the rule along y
        pose[4 * 7 + 2] += 0.02; // env 4: raised
        pose[5 * 7] -= 0.008; // env 5: 1.13 cm in the plane
        pose[5 * 7 + 1] += 0.008;
        gpu.write(&s.box_pose, &pose);
        e.task(MODE_STEP);
        assert_eq!(read(&e, &e.done), want, "box free: {free}");
        assert_eq!(read(&e, &e.time_out), [0.0; 6]);
        let resets: Vec<u32> = gpu.read::<Episode>(&e.episode).unwrap().iter().map(|p| p.resets).collect();
        assert_eq!(resets, want.map(|d| 1 + d as u32), "a knocked environment is reset");
    }
}

fn actions(n: usize, rng: &mut Rng, e: &GraspEnv) -> Tensor<2> {
    let a: Vec<f32> = (0..n * 6).map(|_| rng.uniform(-1.0, 1.0)).collect();
    Tensor::from_data(TensorData::new(a, [n, 6]), &e.sim.gpu.device)
}

#[test]
fn nan_in_one_environment_resets_only_it_and_is_counted() {
    let n = 16;
    let (mut a, mut b) = (env(n, 2), env(n, 2));
    a.reset(false).unwrap();
    b.reset(false).unwrap();
    let mut rng = Rng(1);
    for _ in 0..5 {
        let act = actions(n, &mut rng, &a);
        a.step(act.clone()).unwrap();
        b.step(act).unwrap();
    }
    // poison env 5 of `a` only
    let nv = a.sim.model.nv;
    let mut qvel = read(&a, &a.state.qvel);
    qvel[5 * nv + 2] = f32::NAN;
    a.sim.gpu.write(&a.state.qvel, &qvel);
    let act = actions(n, &mut rng, &a);
    let sa = a.step(act.clone()).unwrap();
    b.step(act).unwrap();
    assert_eq!(a.nonfinite_count().unwrap(), 1);
    assert_eq!(b.nonfinite_count().unwrap(), 0);
    let done = sa.done.into_data().try_to_vec::<f32>().unwrap();
    let reward = sa.reward.into_data().try_to_vec::<f32>().unwrap();
    assert_eq!((done[5], reward[5]), (1.0, 0.0));
    let (qa, qb) = (read(&a, &a.state.qpos), read(&b, &b.state.qpos));
    assert_eq!(&qa[5 * nv..6 * nv], &Config::default().control.default_qpos[..], "env 5 back home");
    for i in (0..n).filter(|&i| i != 5) {
        assert_eq!(&qa[i * nv..(i + 1) * nv], &qb[i * nv..(i + 1) * nv], "env {i} must be untouched");
        assert_eq!(done[i], 0.0);
    }
    assert!(qa.iter().all(|x| x.is_finite()));
}

fn run(seed: u32, n: usize, steps: usize) -> (Vec<f32>, Vec<f32>) {
    let mut e = env(n, seed);
    let first_boxes = {
        e.reset(true).unwrap();
        read(&e, &e.state.box_pose)
    };
    let mut rng = Rng(77);
    let mut trace = Vec::new();
    for k in 0..steps {
        let s = e.step(actions(n, &mut rng, &e)).unwrap();
        if k % 50 == 49 || k == steps - 1 {
            trace.extend(s.obs.policy().unwrap().into_data().try_to_vec::<f32>().unwrap());
        }
    }
    (first_boxes, trace)
}

#[test]
fn same_seed_same_actions_same_observations_and_another_seed_differs() {
    let (n, steps) = (32, 300);
    let (boxes1, obs1) = run(1, n, steps);
    let (boxes1b, obs1b) = run(1, n, steps);
    assert_eq!(boxes1, boxes1b);
    assert_eq!(obs1, obs1b, "same seed and actions must give the same observations");
    let (boxes2, _) = run(2, n, 1);
    assert_ne!(boxes1, boxes2, "another seed must place the boxes elsewhere");
    // a given env index draws the same numbers whatever the number of environments
    let (boxes_small, _) = run(1, 8, 1);
    assert_eq!(&boxes1[..8 * 7], &boxes_small[..]);
}

/// `with_box` gives the observations the task itself computes for the same arm with the box elsewhere.
#[test]
fn with_box_gives_the_tasks_observations_of_a_box_moved_elsewhere() {
    let n = 8;
    let e = fixed_env(n, 3);
    e.reset_all(false);
    let (gpu, m, s) = (e.sim.gpu, &e.sim.model, &e.state);
    gpu.write(&s.qpos, &random_qpos(m, n, 9));
    e.task(MODE_STEP);
    let before = gpu.tensor(&e.obs, [n, N_OBS]).mul_scalar(1.0);
    let mut rng = Rng(17);
    let moved: Vec<f32> = (0..n)
        .flat_map(|_| {
            let yaw = rng.uniform(-1.0, 1.0);
            [rng.uniform(0.2, 0.6), rng.uniform(-0.25, 0.25), 0.025, 0.0, (0.5 * yaw).cos(), (0.5 * yaw).sin(), 0.0]
        })
        .collect();
    gpu.write(&s.box_pose, &moved);
    e.task(MODE_STEP);
    let want = read(&e, &e.obs);
    let got = grasp_gpu::task::grasp::with_box(before.clone(), Tensor::<2>::from_data(TensorData::new(moved, [n, 7]), &gpu.device))
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    assert!(max_abs_diff(&got, &want) < 1e-6, "off by {}", max_abs_diff(&got, &want));
    assert!(max_abs_diff(&before.into_data().try_to_vec::<f32>().unwrap(), &want) > 0.05, "the box moved");
}
