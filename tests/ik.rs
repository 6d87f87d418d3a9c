//! IK on the GPU: the action step and the full solve, against their CPU twins and by what they do.

mod common;

use common::{Rng, down, max_abs_diff, model, random_qpos};
use grasp_gpu::config::Config;
use grasp_gpu::sim::Sim;
use grasp_gpu::twin;
use grasp_gpu::twin::ik::rotation_error;
use grasp_gpu::twin::tree::Tree;

fn home() -> Vec<f32> {
    Config::default().control.default_qpos
}

fn sim() -> Sim {
    Sim::from_model(model(), &Config::default()).unwrap()
}

fn hand_pose(sim: &Sim, q: &[f32]) -> ([f32; 3], [f32; 4]) {
    let mut t = Tree::new(&sim.model.bodies, sim.model.nv);
    t.q.copy_from_slice(q);
    t.fk(&sim.model.bodies);
    (t.xp[sim.model.hand], t.xr[sim.model.hand])
}

fn norm(v: [f32; 3]) -> f32 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

#[test]
fn action_step_matches_cpu_twin() {
    let sim = sim();
    let m = &sim.model;
    let n = 2048;
    let mut rng = Rng(5);
    let qpos = random_qpos(m, n, 21);
    let action: Vec<f32> = (0..n * 6).map(|_| rng.uniform(-1.0, 1.0)).collect();
    let s = sim.state(n).unwrap();
    s.set_qpos(sim.gpu, &qpos);
    sim.gpu.write(&s.ctrl, &vec![f32::NAN; n * m.nv]);
    sim.ik_step(&s, &sim.gpu.upload(&action));
    let gpu: Vec<f32> = sim.gpu.read(&s.ctrl).unwrap();
    let mut want = vec![0.0; n * m.nv];
    twin::ik::ik_step(&m.bodies, &m.dofs, m.hand, &sim.ik_opt, &qpos, &action, &mut want);
    // (J J^T + 1e-4 I) near singular configurations amplifies f32 rounding up to ~1e4 times, and
    // the step itself there reaches radians (a dof held at a limit leaves the others a Jacobian
    // nearer singular still): the error is taken relative to the step, where that exceeds 1.
    let e = (0..n * m.nv).map(|i| (gpu[i] - want[i]).abs() / (want[i] - qpos[i]).abs().max(1.0)).fold(0.0f32, f32::max);
    eprintln!("action IK, GPU vs twin over {n} envs: {e:e} (relative to steps over 1)");
    assert!(e < 1e-3, "{e:e}");
}

#[test]
fn action_step_moves_the_hand_as_asked_and_opens_the_gripper() {
    let sim = sim();
    // +x, then a rotation about world z, from the default pose
    let actions = [[1.0f32, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0, 1.0]];
    let s = sim.state(2).unwrap();
    let mut start = home();
    start[7] = 0.01;
    start[8] = 0.01;
    s.set_qpos(sim.gpu, &start.repeat(2));
    sim.ik_step(&s, &sim.gpu.upload(&actions.concat()));
    let ctrl: Vec<f32> = sim.gpu.read(&s.ctrl).unwrap();
    let (p0, r0) = hand_pose(&sim, &start);
    let (p1, _) = hand_pose(&sim, &ctrl[..9]);
    let (p2, r2) = hand_pose(&sim, &ctrl[9..]);
    let scale = sim.ik_opt.action_scale;
    // one linearised step: the hand goes ~action_scale along x, and turns ~action_scale about z
    assert!(
        (p1[0] - p0[0] - scale).abs() < 0.1 * scale && (p1[1] - p0[1]).abs() < 0.1 * scale && (p1[2] - p0[2]).abs() < 0.1 * scale,
        "{p0:?} -> {p1:?}"
    );
    let turn = rotation_error(r2, r0);
    assert!((turn[2] - scale).abs() < 0.1 * scale && turn[0].abs() < 0.1 * scale && turn[1].abs() < 0.1 * scale, "{turn:?}");
    assert!(norm([p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]]) < 0.1 * scale, "pure rotation moved the hand");
    for c in [&ctrl[..9], &ctrl[9..]] {
        assert_eq!((c[7], c[8]), (sim.ik_opt.gripper, sim.ik_opt.gripper), "fingers go to the open target");
    }
}

#[test]
fn action_step_at_a_joint_limit_gives_the_held_motion_to_the_other_joints() {
    let sim = sim();
    let (m, ik) = (&sim.model, sim.ik_opt);
    // Near the base with the elbow (dof 3) at its lower limit, where a teacher's hand stalled 5 cm
    // beyond the box (docs/experiments/teacher.md, stop 55); the action asks toward the base and down.
    let lo = m.dofs[3].range[0];
    let q = [0.30, -0.17, -0.67, lo, -0.60, 2.74, 0.51, 0.04, 0.04];
    let action = [-0.5f32, 0.0, -0.5, 0.0, 0.0, 0.0];
    let s = sim.state(1).unwrap();
    s.set_qpos(sim.gpu, &q);
    sim.ik_step(&s, &sim.gpu.upload(&action));
    let ctrl: Vec<f32> = sim.gpu.read(&s.ctrl).unwrap();
    let mut want = vec![0.0; m.nv];
    twin::ik::ik_step(&m.bodies, &m.dofs, m.hand, &ik, &q, &action, &mut want);
    let e = max_abs_diff(&ctrl, &want);
    assert!(e < 1e-4, "GPU vs twin at the limit: {e:e}");
    // The plain step (the earlier one) drives the elbow past its limit, where the PD's clamp holds it.
    let mut t = Tree::new(&m.bodies, m.nv);
    t.q.copy_from_slice(&q);
    t.fk(&m.bodies);
    t.jacobian(&m.bodies, m.hand, t.xp[m.hand]);
    let dx = action.map(|a| a * ik.action_scale);
    let mut plain = vec![0.0; m.nv];
    twin::ik::dls(&t.jlin, &t.jang, dx, ik.damping, &mut plain);
    assert!(q[3] + plain[3] < lo - 0.01, "the plain step moves the elbow by {} from its limit", plain[3]);
    let clamped: Vec<f32> = (0..m.nv).map(|i| (q[i] + plain[i]).clamp(m.dofs[i].range[0], m.dofs[i].range[1])).collect();
    assert!(ctrl[..7].iter().zip(&m.dofs).all(|(v, d)| *v >= d.range[0] && *v <= d.range[1]), "targets within the ranges: {ctrl:?}");
    // How far the hand lands from where the action asked, at each step's targets.
    let (p0, r0) = hand_pose(&sim, &q);
    let miss = |target: &[f32]| {
        let (p, r) = hand_pose(&sim, target);
        let turn = rotation_error(r, r0);
        let dp = norm([p[0] - p0[0] - dx[0], p[1] - p0[1] - dx[1], p[2] - p0[2] - dx[2]]);
        (dp, norm([turn[0] - dx[3], turn[1] - dx[4], turn[2] - dx[5]]))
    };
    let ((ours_p, ours_r), (clamp_p, clamp_r)) = (miss(&ctrl), miss(&clamped));
    let linear = |target: &[f32]| {
        let d: Vec<f32> = (0..6)
            .map(|a| (0..7).map(|i| if a < 3 { t.jlin[i][a] } else { t.jang[i][a - 3] } * (target[i] - q[i])).sum::<f32>() - dx[a])
            .collect();
        (norm([d[0], d[1], d[2]]), norm([d[3], d[4], d[5]]))
    };
    eprintln!(
        "asked {:.3} m: missed by {ours_p:.4} m, {ours_r:.4} rad (linearised {:?}); clamping alone {clamp_p:.4} m, {clamp_r:.4} rad (linearised {:?})",
        norm([dx[0], dx[1], dx[2]]),
        linear(&ctrl),
        linear(&clamped)
    );
    assert!(ours_p < 0.5 * clamp_p && ours_r < clamp_r, "the other joints did not take the elbow's motion");
    // `[ik] ranges = false` (the reference's step): the plain step, past the limit.
    let mut cfg = Config::default();
    cfg.ik.ranges = false;
    let reference = Sim::from_model(model(), &cfg).unwrap();
    let s = reference.state(1).unwrap();
    s.set_qpos(reference.gpu, &q);
    reference.ik_step(&s, &reference.gpu.upload(&action));
    let ctrl: Vec<f32> = reference.gpu.read(&s.ctrl).unwrap();
    let e = (0..7).map(|i| (ctrl[i] - q[i] - plain[i]).abs()).fold(0.0f32, f32::max);
    assert!(e < 1e-4, "ranges off: {e:e} from the plain step");
}

/// 1000 hand poses of random configurations (so each is reachable), solved from the default pose.
fn solve_random_poses(sim: &Sim, n: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let m = &sim.model;
    let goal: Vec<f32> = random_qpos(m, n, 33)
        .chunks(m.nq)
        .flat_map(|q| {
            let (p, r) = hand_pose(sim, q);
            [p[0], p[1], p[2], r[0], r[1], r[2], r[3]]
        })
        .collect();
    let s = sim.state(n).unwrap();
    s.set_qpos(sim.gpu, &home().repeat(n));
    sim.gpu.write(&s.ik_goal, &goal);
    sim.gpu.write(&s.ik_solution, &vec![f32::NAN; n * m.nq]);
    sim.gpu.write(&s.ik_converged, &vec![f32::NAN; n]);
    sim.ik_solve(&s);
    (goal, sim.gpu.read(&s.ik_solution).unwrap(), sim.gpu.read(&s.ik_converged).unwrap())
}

#[test]
fn full_solve_reaches_random_reachable_poses_and_flags_them_right() {
    let sim = sim();
    let (m, ik) = (&sim.model, sim.ik_opt);
    let n = 1000;
    let (goal, sol, ok) = solve_random_poses(&sim, n);
    let mut reached = 0;
    for i in 0..n {
        let q = &sol[i * m.nq..][..m.nq];
        for (d, v) in m.dofs.iter().zip(q) {
            assert!(*v >= d.range[0] && *v <= d.range[1], "env {i}: solution outside the joint range");
        }
        let g = &goal[i * 7..][..7];
        let (p, r) = hand_pose(&sim, q);
        let ep = norm([g[0] - p[0], g[1] - p[1], g[2] - p[2]]);
        let er = norm(rotation_error([g[3], g[4], g[5], g[6]], r));
        // The flag is the shader's own f32 check; re-checked here on the CPU's f32 pose, with a hair
        // of slack for poses right at the tolerance.
        match ok[i] {
            1.0 => assert!(ep < ik.pos_tol * 1.01 && er < ik.rot_tol * 1.01, "env {i} flagged converged at {ep} m, {er} rad"),
            0.0 => assert!(ep > ik.pos_tol * 0.99 || er > ik.rot_tol * 0.99, "env {i} flagged not converged at {ep} m, {er} rad"),
            f => panic!("env {i}: converged flag {f}"),
        }
        reached += (ok[i] == 1.0) as usize;
    }
    eprintln!("full IK: {reached} of {n} random reachable poses within {} m and {} rad", ik.pos_tol, ik.rot_tol);
    assert!(reached >= n * 3 / 4, "only {reached} of {n} reached");
}

#[test]
fn full_solve_matches_cpu_twin() {
    let sim = sim();
    let m = &sim.model;
    let n = 1000;
    let (goal, _, ok) = solve_random_poses(&sim, n);
    let (mut want, mut want_ok, mut want_ctrl) = (vec![0.0; n * m.nq], vec![0.0; n], vec![0.0; n * m.nv]);
    twin::ik::ik_solve(&m.bodies, &m.dofs, m.hand, &sim.ik_opt, &home().repeat(n), &goal, &mut want, &mut want_ok, &mut want_ctrl);
    for (i, c) in want_ctrl.chunks(m.nv).enumerate() {
        assert_eq!((c[7], c[8]), (sim.ik_opt.gripper, sim.ik_opt.gripper), "env {i}: the twin's fingers");
        assert_eq!(&c[..7], &want[i * m.nq..][..7], "env {i}: the twin's arm targets are its solution");
    }
    // Iterating amplifies rounding differences, and the arm is redundant (7 joints for 6 pose
    // numbers): solutions drift apart along the null space, and a solve stuck at a limit or a
    // singularity wanders chaotically. What must agree is the verdict; that a converged solution
    // really reaches its goal is checked above.
    let verdicts = (0..n).filter(|&i| ok[i] != want_ok[i]).count();
    let reached = want_ok.iter().filter(|&&v| v == 1.0).count();
    eprintln!("full IK, GPU vs twin: verdicts differ in {verdicts} of {n} environments (twin reached {reached})");
    assert!(verdicts <= n / 100, "verdicts differ in {verdicts} of {n} environments");
}

/// The hand pointing down (its z along -z), turned by `yaw` about the vertical.
#[test]
fn scripted_reach_follows_a_descent_close_and_lift() {
    let sim = sim();
    let (m, gpu) = (&sim.model, sim.gpu);
    let n = 64;
    let mut rng = Rng(12);
    // Per environment: a place over the reset area and a yaw; the hand starts 0.15 m above it.
    let spots: Vec<([f32; 3], f32)> =
        (0..n).map(|_| ([rng.uniform(0.3, 0.6), rng.uniform(-0.2, 0.2), 0.3], rng.uniform(-0.7, 0.7))).collect();
    let goal_at =
        |dz: f32| -> Vec<f32> { spots.iter().flat_map(|(p, yaw)| [p[0], p[1], p[2] + dz].into_iter().chain(down(*yaw))).collect() };
    let s = sim.state(n).unwrap();
    s.set_qpos(gpu, &home().repeat(n));
    gpu.write(&s.ik_goal, &goal_at(0.0));
    sim.reach(&s, false);
    let start: Vec<f32> = gpu.read(&s.ik_solution).unwrap();
    assert!(gpu.read::<f32>(&s.ik_converged).unwrap().iter().all(|&c| c == 1.0), "every start pose is reachable");
    s.set_qpos(gpu, &start);
    // Descend 0.15 m in 1 s, close for 1 s, lift 0.3 m in 1 s: one IK target per control step.
    let phases: [(f32, f32, bool); 3] = [(0.0, -0.15, false), (-0.15, -0.15, true), (-0.15, 0.15, true)];
    for (k, (from, to, closed)) in phases.into_iter().enumerate() {
        for step in 1..=100 {
            gpu.write(&s.ik_goal, &goal_at(from + (to - from) * step as f32 / 100.0));
            sim.reach(&s, closed);
            sim.physics(&s);
        }
        sim.forward(&s);
        let f = s.read(gpu).unwrap();
        let ctrl: Vec<f32> = gpu.read(&s.ctrl).unwrap();
        let goal = goal_at(to);
        let converged = gpu.read::<f32>(&s.ik_converged).unwrap().iter().filter(|&&c| c == 1.0).count();
        let (mut worst_p, mut worst_r, mut worst_finger, mut mean_p) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
        for i in 0..n {
            let o = (i * m.n_body() + m.hand) * 3;
            let r = (i * m.n_body() + m.hand) * 4;
            let g = &goal[i * 7..][..7];
            let e = norm([g[0] - f.xpos[o], g[1] - f.xpos[o + 1], g[2] - f.xpos[o + 2]]);
            worst_p = worst_p.max(e);
            mean_p += e / n as f32;
            worst_r =
                worst_r.max(norm(rotation_error([g[3], g[4], g[5], g[6]], [f.xquat[r], f.xquat[r + 1], f.xquat[r + 2], f.xquat[r + 3]])));
            let want = if closed { 0.0 } else { 0.04 };
            assert_eq!((ctrl[i * m.nv + 7], ctrl[i * m.nv + 8]), (want, want), "env {i}: gripper targets");
            worst_finger = worst_finger.max((f.qpos[i * m.nq + 7] - want).abs().max((f.qpos[i * m.nq + 8] - want).abs()));
        }
        println!(
            "phase {k}: IK converged in {converged} of {n}; hand error mean {mean_p:.2e} m, worst {worst_p:.2e} m, {worst_r:.2e} rad; fingers within {worst_finger:.2e} m of their target"
        );
        // The PD trails a target moving at speed v by v kv/kp (0.1 s for the arm joints), and
        // gravity makes the hand sag by a few mm under kp = 4500 (the same in MuJoCo with these gains).
        let speed = (to - from).abs() / 1.0;
        let lag = speed * sim.model.dofs[0].kv / sim.model.dofs[0].kp;
        assert!(worst_p < lag + 0.01 && worst_r < 0.02, "phase {k}: {worst_p} m (lag {lag} m), {worst_r} rad");
        assert!(worst_finger < 2e-3, "phase {k}: fingers {worst_finger} m from target");
    }
}
