//! Contacts (shaders/collide.wgsl, shaders/solve.wgsl): narrow phase and solver against their CPU
//! twins, a free box settling on the ground without gaining energy, MuJoCo's resting pose, and the
//! scripted grasp of the recipe's box from the true box pose.

mod common;

use common::{Rng, down, max_abs_diff, rotation_angle};
use grasp_gpu::config::Config;
use grasp_gpu::layout::model::{CON_BOX, CON_GROUND, Contact, FreeBox, Impulse, MAX_CON, NO_KEY};
use grasp_gpu::sim::{Sim, State};
use grasp_gpu::twin;

fn free_config() -> Config {
    let mut cfg = Config::default();
    cfg.task.box_free = true;
    cfg
}

/// Far enough from the robot that no link can reach it.
const AWAY: f32 = 1.5;

/// A state whose arm holds its home pose and whose boxes start at `pose` (n, 7) with `vel` (n, 6).
fn boxes(sim: &Sim, cfg: &Config, pose: &[f32], vel: &[f32]) -> State {
    let n = pose.len() / 7;
    let s = sim.state(n).unwrap();
    let home = cfg.control.default_qpos.repeat(n);
    s.set_qpos(sim.gpu, &home);
    s.set_ctrl(sim.gpu, &home);
    sim.gpu.write(&s.box_pose, pose);
    sim.gpu.write(&s.box_vel, vel);
    s
}

fn read(sim: &Sim, s: &State) -> (Vec<f32>, Vec<f32>) {
    (sim.gpu.read(&s.box_pose).unwrap(), sim.gpu.read(&s.box_vel).unwrap())
}

/// Kinetic + potential energy (J) of box `b` at pose (7) and velocity (6).
fn energy(b: &FreeBox, g: f32, pose: &[f32], vel: &[f32]) -> f64 {
    let q = [pose[3], pose[4], pose[5], pose[6]];
    let w = [vel[3], vel[4], vel[5]];
    let iw = twin::solve::inertia_mul(q, b.inertia, w);
    let v2: f32 = vel[..3].iter().map(|x| x * x).sum();
    (0.5 * b.mass * v2 + 0.5 * twin::math::dot(w, iw) + b.mass * g * pose[2]) as f64
}

const Q_DOWN: [f32; 4] = [0.0, 1.0, 0.0, 0.0];

/// Random states where everything touches something: arms anywhere in their ranges (some links on
/// or in the ground) with a box at the midpoint of the fingers, shifted by up to 2 cm and turned at
/// random, or resting on or in the ground under the hand; every 4th box fixed.
fn touching(sim: &Sim, n: usize, seed: u64) -> twin::physics::Physics {
    let m = &sim.model;
    let mut rng = Rng(seed);
    let mut p = twin::physics::Physics::new(m, sim.free_box, n);
    p.qpos = common::random_qpos(m, n, seed);
    p.qvel = (0..n * m.nv).map(|_| rng.uniform(-1.0, 1.0)).collect();
    p.ctrl = p.qpos.iter().map(|q| q + rng.uniform(-0.2, 0.2)).collect();
    let (mut xpos, mut xquat) = (vec![0.0; n * m.n_body() * 3], vec![0.0; n * m.n_body() * 4]);
    twin::kinematics::kinematics(&m.bodies, m.nq, &p.qpos, &mut xpos, &mut xquat);
    for i in 0..n {
        let f = |b: usize, k: usize| xpos[(i * m.n_body() + b) * 3 + k];
        let mid: Vec<f32> = (0..3).map(|k| 0.5 * (f(m.left_finger, k) + f(m.right_finger, k)) + rng.uniform(-0.02, 0.02)).collect();
        let q = common::random_quat(&mut rng);
        let z = if i % 2 == 0 { mid[2] } else { rng.uniform(0.0, 0.05) };
        p.box_pose[i * 7..][..7].copy_from_slice(&[mid[0], mid[1], z, q[0], q[1], q[2], q[3]]);
        for k in 0..6 {
            p.box_vel[i * 6 + k] = rng.uniform(-0.5, 0.5);
        }
        p.boxes[i].free = (i % 4 != 0) as u32;
    }
    p
}

fn upload(sim: &Sim, p: &twin::physics::Physics) -> State {
    let s = sim.state(p.boxes.len()).unwrap();
    s.set_qpos(sim.gpu, &p.qpos);
    s.set_qvel(sim.gpu, &p.qvel);
    s.set_ctrl(sim.gpu, &p.ctrl);
    sim.gpu.write(&s.boxes, &p.boxes);
    sim.gpu.write(&s.box_pose, &p.box_pose);
    sim.gpu.write(&s.box_vel, &p.box_vel);
    s
}

#[test]
fn narrow_phase_matches_cpu_twin() {
    let sim = Sim::new(&free_config()).unwrap();
    let n = 2048;
    let mut p = touching(&sim, n, 31);
    let s = upload(&sim, &p);
    let nan = Contact { pos: [f32::NAN; 4], normal: [f32::NAN; 4], body_a: 7, body_b: 7, key: 7, pad0: 0 };
    sim.gpu.write(&s.contacts, &vec![nan; n * MAX_CON]);
    sim.gpu.write(&s.ncon, &vec![u32::MAX; n]);
    sim.collide(&s);
    let gc: Vec<Contact> = sim.gpu.read(&s.contacts).unwrap();
    let gn: Vec<u32> = sim.gpu.read(&s.ncon).unwrap();
    let geoms = sim.model.moving_collision_geoms();
    twin::collide::collide(&sim.model.bodies, &geoms, &sim.opt, sim.model.nq, &p.qpos, &p.boxes, &p.box_pose, &mut p.contacts, &mut p.ncon);
    // Same f32 formulas: the contact sets are equal and the numbers agree to rounding.
    assert_eq!(gn, p.ncon, "contact counts");
    let (mut worst, mut kinds) = (0f32, [0usize; 3]);
    for i in 0..n {
        for k in 0..gn[i] as usize {
            let (g, c) = (&gc[i * MAX_CON + k], &p.contacts[i * MAX_CON + k]);
            assert_eq!((g.body_a, g.body_b), (c.body_a, c.body_b), "env {i} contact {k}");
            worst = worst.max(max_abs_diff(&g.pos, &c.pos)).max(max_abs_diff(&g.normal, &c.normal));
            let n3 = twin::math::dot([g.normal[0], g.normal[1], g.normal[2]], [g.normal[0], g.normal[1], g.normal[2]]);
            assert!((n3 - 1.0).abs() < 1e-5 && g.pos[3] < 0.002, "env {i} contact {k}: {g:?}");
            kinds[match (g.body_a, g.body_b) {
                (CON_GROUND, CON_BOX) => 0,
                (CON_BOX, _) => 1,
                _ => 2,
            }] += 1;
        }
    }
    println!("{n} envs: {} contacts (box-ground, arm-box, arm-ground: {kinds:?}); max |gpu - cpu| {worst:.2e}", gn.iter().sum::<u32>());
    // Points come through the tree's chain of rotations; normals of a sphere near a box edge are a
    // short difference vector normalised: a few 1e-6 of rounding either way.
    assert!(worst < 5e-5, "{worst}");
    assert!(kinds.iter().all(|&k| k > 100), "every kind of pair is exercised: {kinds:?}");
}

#[test]
fn contact_solve_matches_cpu_twin() {
    let sim = Sim::new(&free_config()).unwrap();
    let n = 2048;
    let mut p = touching(&sim, n, 32);
    let s = upload(&sim, &p);
    let read = |b| -> Vec<f32> { sim.gpu.read(b).unwrap() };
    let nv = sim.model.nv;
    // Two substeps: the first from a cold start, the second warm-started from the impulses the
    // twin's first left (uploaded with its state, so that both sides start equal).
    for substep in 0..2 {
        if substep == 1 {
            sim.gpu.write(&s.qpos, &p.qpos);
            sim.gpu.write(&s.qvel, &p.qvel);
            sim.gpu.write(&s.box_pose, &p.box_pose);
            sim.gpu.write(&s.box_vel, &p.box_vel);
            sim.gpu.write(&s.impulse, &p.impulse);
        }
        let last = p.impulse.clone();
        sim.dynamics(&s);
        sim.collide(&s);
        sim.gpu.write(&s.qvel, &vec![f32::NAN; p.qvel.len()]);
        sim.solve(&s);
        p.substep(&sim.model, &sim.model.moving_collision_geoms(), &sim.opt, sim.contacts);
        let (gq, gv, gp, gw) = (read(&s.qpos), read(&s.qvel), read(&s.box_pose), read(&s.box_vel));
        let gi: Vec<Impulse> = sim.gpu.read(&s.impulse).unwrap();
        // Same formulas, but 8 Gauss-Seidel sweeps do not converge where a limb is buried deep in
        // a fixed box (the random states make a few such): there the iterate depends on rounding.
        // Every other environment agrees to the rounding of the Cholesky solves: 1e-3 in joint
        // velocity and h times that in position (relative where the random states spin a joint faster
        // than 1 rad/s), and the
        // box's small inertia (3e-5 kg m^2) makes its angular velocity ten times as sensitive.
        // Impulses agree to 1e-3 of the environment's largest (at least 1 N s).
        let (mut worst, mut off, mut warm, mut edge) = ([0f32; 5], 0, 0, 0);
        for i in 0..n {
            let (gi, ci) = (&gi[i * MAX_CON..][..MAX_CON], &p.impulse[i * MAX_CON..][..MAX_CON]);
            if gi.iter().zip(ci).any(|(g, c)| g.key != c.key) {
                edge += 1; // a point within rounding of the contact margin: found on one side only
                continue;
            }
            let lambda = |w: &[Impulse]| -> Vec<f32> { w.iter().flat_map(|w| [w.n, w.t1, w.t2]).collect() };
            let size = |x: &[f32]| x.iter().fold(1f32, |m, v| m.max(v.abs()));
            let e = [
                max_abs_diff(&gq[i * nv..][..nv], &p.qpos[i * nv..][..nv]) / size(&p.qvel[i * nv..][..nv]),
                max_abs_diff(&gv[i * nv..][..nv], &p.qvel[i * nv..][..nv]) / size(&p.qvel[i * nv..][..nv]),
                max_abs_diff(&gp[i * 7..][..7], &p.box_pose[i * 7..][..7]),
                max_abs_diff(&gw[i * 6..][..6], &p.box_vel[i * 6..][..6]),
                max_abs_diff(&lambda(gi), &lambda(ci)) / size(&lambda(ci)),
            ];
            if e[1] > 2e-3 || e[3] > 1e-2 {
                off += 1;
                assert!(p.boxes[i].free == 0, "substep {substep}, env {i} (free box, {} contacts) differs: {e:?}", p.ncon[i]);
            } else {
                worst = std::array::from_fn(|k| worst[k].max(e[k]));
            }
            let used = (p.ncon[i] as usize).min(MAX_CON);
            assert!(ci[used..].iter().all(|w| *w == Impulse::NONE), "env {i}: slots past the contacts are unused");
            warm += ci[..used].iter().filter(|w| last[i * MAX_CON..][..MAX_CON].iter().any(|l| l.key == w.key && l.key != NO_KEY)).count();
        }
        let contacts: u32 = p.ncon.iter().sum();
        println!(
            "substep {substep} of {n} envs with {contacts} contacts ({warm} warm-started): {edge} with other contacts, {off} unconverged; the rest max |gpu - cpu| qpos {:.2e}, qvel {:.2e}, box pose {:.2e}, box velocity {:.2e}, impulses (relative) {:.2e}",
            worst[0], worst[1], worst[2], worst[3], worst[4]
        );
        // In the second substep most contacts persist (the warm start is exercised).
        assert!(substep == 0 || warm * 2 > contacts as usize, "{warm} of {contacts} warm-started");
        assert!(off <= n / 100 && edge <= n / 500, "{off} environments differ, {edge} have other contacts");
        assert!(worst[0] < 1e-5 && worst[2] < 1e-5, "positions {:e} {:e}", worst[0], worst[2]);
        assert!(worst[4] < 1e-3, "impulses {:e}", worst[4]);
        for i in (0..n).step_by(4) {
            assert_eq!(&read(&s.box_pose)[i * 7..][..7], &p.box_pose[i * 7..][..7], "fixed box {i}");
        }
    }
}

#[test]
fn a_box_on_the_ground_touches_it_at_its_four_lowest_corners() {
    let cfg = free_config();
    let sim = Sim::new(&cfg).unwrap();
    let half = sim.free_box.half;
    // resting flat, 1 mm in, and 1 mm up (speculative), 3 mm up (no contact)
    let heights = [half[2], half[2] - 0.001, half[2] + 0.001, half[2] + 0.003];
    let pose: Vec<f32> = heights.iter().flat_map(|&z| [AWAY, 0.0, z, 0.0, 1.0, 0.0, 0.0]).collect();
    let s = boxes(&sim, &cfg, &pose, &vec![0.0; 6 * heights.len()]);
    sim.collide(&s);
    let c: Vec<Contact> = sim.gpu.read(&s.contacts).unwrap();
    let ncon: Vec<u32> = sim.gpu.read(&s.ncon).unwrap();
    assert_eq!(ncon, [4, 4, 4, 0]);
    for (i, z) in heights.iter().take(3).enumerate() {
        for k in 0..4 {
            let con = &c[i * MAX_CON + k];
            assert_eq!((con.body_a, con.body_b, con.normal), (CON_GROUND, CON_BOX, [0.0, 0.0, 1.0, 1.0]));
            assert!((con.pos[3] - (z - half[2])).abs() < 1e-6 && (con.pos[2] - con.pos[3]).abs() < 1e-6, "{con:?}");
        }
    }
}

#[test]
fn a_dropped_box_settles_at_rest_on_its_face() {
    let cfg = free_config();
    let sim = Sim::new(&cfg).unwrap();
    let half = sim.free_box.half;
    // flat from 0.1 m (its lowest face 0.1 m above the ground), and tilted 40 degrees about (1, 1, 0)
    let tilted = twin::math::quat_normalize([0.9396926, 0.2418448, 0.2418448, 0.0]);
    let pose: Vec<f32> = [[AWAY, 0.0, half[2] + 0.1], [AWAY, 0.2, 0.15]]
        .iter()
        .zip([Q_DOWN, tilted])
        .flat_map(|(p, q)| p.iter().chain(&q).copied().collect::<Vec<_>>())
        .collect();
    let s = boxes(&sim, &cfg, &pose, &[0.0; 12]);
    let steps = |k: usize| (0..k).for_each(|_| sim.physics(&s));
    steps(200);
    let (at2, _) = read(&sim, &s);
    for i in 0..2 {
        let q = [at2[i * 7 + 3], at2[i * 7 + 4], at2[i * 7 + 5], at2[i * 7 + 6]];
        // Which box axis points up, and the height it rests at.
        let up = (0..3)
            .map(|a| {
                let mut e = [0.0; 3];
                e[a] = 1.0;
                twin::math::quat_rotate(q, e)[2]
            })
            .collect::<Vec<_>>();
        let axis = (0..3).max_by(|&a, &b| up[a].abs().total_cmp(&up[b].abs())).unwrap();
        let rest = half[axis];
        println!(
            "box {i} after 2 s: centre {:?}, resting on the face normal to its axis {axis}, height error {:.2e} m",
            &at2[i * 7..i * 7 + 3],
            at2[i * 7 + 2] - rest
        );
        assert!((at2[i * 7 + 2] - rest).abs() < 1e-3 && up[axis].abs() > 0.9999, "box {i}: {:?}", &at2[i * 7..i * 7 + 7]);
    }
    steps(1000);
    let (at12, vel) = read(&sim, &s);
    for i in 0..2 {
        let d: f32 = (0..3).map(|k| (at12[i * 7 + k] - at2[i * 7 + k]).powi(2)).sum::<f32>().sqrt();
        let qa = [3, 4, 5, 6].map(|k| at2[i * 7 + k] as f64);
        let qb = [3, 4, 5, 6].map(|k| at12[i * 7 + k] as f64);
        let turn = rotation_angle(qa, qb).to_degrees();
        println!("box {i} from 2 s to 12 s: moved {d:.2e} m, turned {turn:.2e} deg, velocity {:?}", &vel[i * 6..i * 6 + 6]);
        assert!(d < 1e-3 && turn < 0.5, "box {i}: moved {d} m, turned {turn} deg");
    }
}

#[test]
fn a_tossed_box_never_gains_energy() {
    let cfg = free_config();
    let sim = Sim::new(&cfg).unwrap();
    let b = sim.free_box;
    let g = -cfg.sim.gravity[2];
    let mut rng = Rng(4);
    let n = 64;
    let mut pose = Vec::new();
    let mut vel = Vec::new();
    for _ in 0..n {
        let q = common::random_quat(&mut rng);
        pose.extend([AWAY, 0.0, rng.uniform(0.08, 0.3), q[0], q[1], q[2], q[3]]);
        vel.extend([
            rng.uniform(-1.0, 1.0),
            rng.uniform(-1.0, 1.0),
            rng.uniform(-1.0, 2.0),
            rng.uniform(-8.0, 8.0),
            rng.uniform(-8.0, 8.0),
            rng.uniform(-8.0, 8.0),
        ]);
    }
    let s = boxes(&sim, &cfg, &pose, &vel);
    let e0: Vec<f64> = (0..n).map(|i| energy(&b, g, &pose[i * 7..i * 7 + 7], &vel[i * 6..i * 6 + 6])).collect();
    let mut worst = f64::MIN;
    for _ in 0..300 {
        sim.physics(&s);
        let (p, v) = read(&sim, &s);
        for i in 0..n {
            let e = energy(&b, g, &p[i * 7..i * 7 + 7], &v[i * 6..i * 6 + 6]);
            worst = worst.max((e - e0[i]) / e0[i]);
        }
    }
    println!("{n} tossed boxes over 3 s: largest (E - E0) / E0 = {worst:.2e}");
    // f32 rounding of the energy itself: 1e-5 of E0.
    assert!(worst < 1e-5, "energy grew by {worst} of its initial value");
}

#[test]
fn the_resting_pose_agrees_with_mujoco() {
    let golden: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/box_golden.json")).unwrap())
            .unwrap();
    let cfg = free_config();
    let sim = Sim::new(&cfg).unwrap();
    let mass = golden["mass"].as_f64().unwrap() as f32;
    assert!((mass - sim.free_box.mass).abs() < 1e-6, "golden box mass {mass}, ours {}", sim.free_box.mass);
    let f = |v: &serde_json::Value| v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect::<Vec<f32>>();
    let names = ["drop_flat", "drop_tilted", "toss"];
    let (mut pose, mut vel) = (Vec::new(), Vec::new());
    // MuJoCo's boxes start at x = 0.4 without a robot: ours start AWAY from the arm, the same shift
    // applied to MuJoCo's final poses.
    let shift = |mut p: Vec<f32>| {
        p[0] += AWAY - 0.4;
        p
    };
    for name in names {
        let c = &golden["cases"][name];
        pose.extend(shift(f(&c["pos"])).into_iter().chain(twin::math::quat_normalize(f(&c["quat"]).try_into().unwrap())));
        vel.extend(f(&c["vel"]).into_iter().chain(f(&c["omega"])));
    }
    let s = boxes(&sim, &cfg, &pose, &vel);
    for _ in 0..1200 {
        sim.physics(&s);
    }
    let (ours, _) = read(&sim, &s);
    for (i, name) in names.iter().enumerate() {
        let last = golden["cases"][name]["samples"].as_array().unwrap().last().unwrap();
        let (rp, rq) = (shift(f(&last["pos"])), f(&last["quat"]));
        let d: f32 = (0..3).map(|k| (ours[i * 7 + k] - rp[k]).powi(2)).sum::<f32>().sqrt();
        let turn = rotation_angle([3, 4, 5, 6].map(|k| ours[i * 7 + k] as f64), [0, 1, 2, 3].map(|k| rq[k] as f64)).to_degrees();
        println!("{name} after 12 s: ours {:?}, MuJoCo {rp:?}: {d:.2e} m, {turn:.2} deg apart", &ours[i * 7..i * 7 + 3]);
        if *name == "drop_flat" {
            assert!(d < 1e-3 && turn < 0.5, "{name}: {d} m, {turn} deg from MuJoCo");
        }
    }
}

#[test]
fn the_scripted_grasp_lifts_boxes_from_their_true_pose() {
    let cfg = free_config();
    let sim = Sim::new(&cfg).unwrap();
    let (gpu, m) = (sim.gpu, &sim.model);
    let n = 1000;
    let t = &cfg.task;
    let mut rng = Rng(77);
    // The recipe's reset distribution: the box 5 mm into the ground (z = 0.025), which the ground pushes out.
    let spots: Vec<([f32; 3], f32)> = (0..n)
        .map(|_| {
            let (x, y) = (rng.uniform(t.box_x[0], t.box_x[1]), rng.uniform(t.box_y[0], t.box_y[1]));
            ([x, y, t.box_z], rng.uniform(t.box_yaw[0], t.box_yaw[1]))
        })
        .collect();
    let pose: Vec<f32> = spots.iter().flat_map(|(p, yaw)| p.iter().copied().chain(down(*yaw))).collect();
    let s = boxes(&sim, &cfg, &pose, &vec![0.0; 6 * n]);
    // The grasp pose: the fingertip pads' centres at the height of the centre of the box resting on
    // the ground (so that a finger touching first pushes it where tipping it over is hardest), the
    // gripper's closing axis (the hand's y) along the box's short side (its y), i.e. the hand
    // turned by the box's yaw.
    let grasp_z = sim.free_box.half[2] + common::fingertip_depth(&sim.model);
    let goal_at =
        |dz: f32| -> Vec<f32> { spots.iter().flat_map(|(p, yaw)| [p[0], p[1], grasp_z + dz].into_iter().chain(down(*yaw))).collect() };
    gpu.write(&s.ik_goal, &goal_at(0.15));
    // From home, the damped least squares run into joint 4's limit for boxes near the base (the
    // poses are reachable on another branch): those start again, alternately from the solution of
    // the nearest solved goal and from a random configuration, as IK with restarts does; each
    // environment keeps its best solution (position error in m plus rotation error in rad).
    let nq = m.nq;
    let goal = goal_at(0.15);
    let error = |i: usize, q: &[f32]| -> f32 {
        let mut tree = twin::tree::Tree::new(&m.bodies, m.nv);
        tree.q.copy_from_slice(q);
        tree.fk(&m.bodies);
        let g = &goal[i * 7..][..7];
        let dp = twin::math::sub([g[0], g[1], g[2]], tree.xp[m.hand]);
        let dr = twin::ik::rotation_error([g[3], g[4], g[5], g[6]], tree.xr[m.hand]);
        twin::math::dot(dp, dp).sqrt() + twin::math::dot(dr, dr).sqrt()
    };
    let mut start: Vec<f32> = s.read(gpu).unwrap().qpos;
    let mut best = vec![f32::INFINITY; n];
    for round in 0..20 {
        sim.reach(&s, false);
        let sol: Vec<f32> = gpu.read(&s.ik_solution).unwrap();
        for i in 0..n {
            let e = error(i, &sol[i * nq..][..nq]);
            if e < best[i] {
                best[i] = e;
                start[i * nq..][..nq].copy_from_slice(&sol[i * nq..][..nq]);
            }
        }
        let random = common::random_qpos(m, n, 1000 + round);
        let solved: Vec<usize> = (0..n).filter(|&i| best[i] < 2e-3).collect();
        let near = |i: usize| -> usize {
            let d = |j: usize| {
                (0..3).map(|k| (goal[i * 7 + k] - goal[j * 7 + k]).powi(2)).sum::<f32>() + (spots[i].1 - spots[j].1).powi(2) * 0.01
            };
            *solved.iter().min_by(|&&a, &&b| d(a).total_cmp(&d(b))).unwrap_or(&i)
        };
        let q: Vec<f32> = (0..n)
            .flat_map(|i| match (best[i] < 2e-3, round % 2) {
                (true, _) => start[i * nq..][..nq].to_vec(),
                (false, 0) => start[near(i) * nq..][..nq].to_vec(),
                (false, _) => random[i * nq..][..nq].to_vec(),
            })
            .collect();
        s.set_qpos(gpu, &q);
    }
    let worst = best.iter().fold(0f32, |a, &b| a.max(b));
    println!("start poses: {} of {n} within 2 mm + rad of the goal, the worst {worst:.4}", best.iter().filter(|&&e| e < 2e-3).count());
    s.set_qpos(gpu, &start);
    s.set_ctrl(gpu, &start);
    // Hold there for 0.5 s while the box settles; then descend 0.15 m in 1 s, close for 1 s, lift
    // 0.3 m in 1 s and hold for 1 s: one IK target per control step.
    let phases: [(f32, f32, bool, usize); 5] =
        [(0.15, 0.15, false, 50), (0.15, 0.0, false, 100), (0.0, 0.0, true, 100), (0.0, 0.3, true, 100), (0.3, 0.3, true, 100)];
    let height = || -> Vec<f32> { read(&sim, &s).0.chunks(7).map(|p| p[2]).collect() };
    let (mut z0, mut top) = (vec![0.0f32; n], vec![f32::MIN; n]);
    for (k, &(from, to, closed, steps)) in phases.iter().enumerate() {
        for step in 1..=steps {
            gpu.write(&s.ik_goal, &goal_at(from + (to - from) * step as f32 / steps as f32));
            sim.reach(&s, closed);
            sim.physics(&s);
            if k == 4 {
                top = top.iter().zip(height()).map(|(a, b)| a.max(b)).collect();
            }
        }
        let z = height();
        if k == 0 {
            z0 = z.clone();
        }
        let (lo, hi) = z.iter().fold((f32::MAX, f32::MIN), |(lo, hi), &v| (lo.min(v), hi.max(v)));
        println!("phase {k}: box heights {lo:.4} .. {hi:.4} m; {} below 2 cm", z.iter().filter(|&&v| v < 0.02).count());
    }
    // Lifted: at least 0.25 m above where it settled, at the end of the hold (the PD trails the
    // moving target by v kv / kp = 3 cm, so the box still rises at the start of the hold). Held:
    // it never slipped more than 5 mm down from its highest during the hold.
    let z = height();
    let f = s.read(gpu).unwrap();
    let good = |i: usize| z[i] - z0[i] >= 0.25 && top[i] - z[i] <= 0.005;
    let ok = (0..n).filter(|&i| good(i)).count();
    for i in (0..n).filter(|&i| !good(i)).take(10) {
        println!(
            "env {i}: box at {:?} yaw {:.3}, start pose {:.4} (m + rad) off: lifted {:.3} m, slipped {:.3} m; fingers {:?}",
            spots[i].0,
            spots[i].1,
            best[i],
            z[i] - z0[i],
            top[i] - z[i],
            &f.qpos[i * m.nq + 7..i * m.nq + 9]
        );
    }
    println!("{ok} of {n} boxes lifted at least 0.25 m and held for 1 s");
    assert!(ok * 100 >= 99 * n, "only {ok} of {n} lifted and held");
}

#[test]
fn a_squeezed_box_hangs_still() {
    let cfg = free_config();
    let sim = Sim::new(&cfg).unwrap();
    let (gpu, m) = (sim.gpu, &sim.model);
    let n = 8;
    let s = sim.state(n).unwrap();
    let hand: Vec<f32> =
        (0..n).flat_map(|i| [0.35 + 0.03 * i as f32, -0.1 + 0.03 * i as f32, 0.4].into_iter().chain(down(0.1 * i as f32 - 0.4))).collect();
    s.set_qpos(gpu, &cfg.control.default_qpos.repeat(n));
    gpu.write(&s.ik_goal, &hand);
    for _ in 0..3 {
        sim.reach(&s, false);
        let q: Vec<f32> = gpu.read(&s.ik_solution).unwrap();
        s.set_qpos(gpu, &q);
    }
    let mut q: Vec<f32> = gpu.read(&s.ik_solution).unwrap();
    let gap = sim.free_box.half[1] - 0.0015 + 0.001; // tip pads 1 mm from the box's faces
    for i in 0..n {
        q[i * m.nq + 7] = gap;
        q[i * m.nq + 8] = gap;
    }
    s.set_qpos(gpu, &q);
    let d = common::fingertip_depth(&sim.model);
    let pose: Vec<f32> = hand.chunks(7).flat_map(|h| [h[0], h[1], h[2] - d, h[3], h[4], h[5], h[6]]).collect();
    gpu.write(&s.box_pose, &pose);
    // The fingers close the 1 mm in a few hundredths of a second (the box falls meanwhile and the arm
    // sags under the new load); from then on the box hangs still for 1.5 s.
    let mut held = Vec::new();
    for step in 0..200 {
        sim.reach(&s, true);
        sim.physics(&s);
        if step == 49 {
            held = read(&sim, &s).0;
        }
    }
    let (p, _) = read(&sim, &s);
    for i in 0..n {
        let fell = pose[i * 7 + 2] - held[i * 7 + 2];
        let d: f32 = (0..3).map(|k| (p[i * 7 + k] - held[i * 7 + k]).powi(2)).sum::<f32>().sqrt();
        let turn = rotation_angle([3, 4, 5, 6].map(|k| held[i * 7 + k] as f64), [3, 4, 5, 6].map(|k| p[i * 7 + k] as f64)).to_degrees();
        println!("box {i}: fell {fell:.4} m while the fingers closed, then moved {d:.2e} m and turned {turn:.3} deg in 1.5 s");
        assert!(fell < 0.01 && d < 1e-3 && turn < 0.5, "box {i}: fell {fell} m, then moved {d} m, turned {turn} deg");
    }
}
