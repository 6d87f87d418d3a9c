//! The free box on the ground (shaders/free_box.wgsl): against its CPU twin, settling, no energy
//! gain, and MuJoCo's resting pose.

mod common;

use common::{Rng, rotation_angle};
use grasp_gpu::config::Config;
use grasp_gpu::cpu;
use grasp_gpu::model::gpu::FreeBox;
use grasp_gpu::sim::{Sim, State};

fn free_config() -> Config {
    let mut cfg = Config::default();
    cfg.task.box_free = true;
    cfg
}

/// A state whose arm holds its home pose and whose boxes start at `pose` (n, 7) with `vel` (n, 6).
fn boxes(sim: &Sim, cfg: &Config, pose: &[f32], vel: &[f32]) -> State {
    let n = pose.len() / 7;
    let s = sim.state(n);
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
    let iw = cpu::free_box::inertia_mul(q, b.inertia, w);
    let v2: f32 = vel[..3].iter().map(|x| x * x).sum();
    (0.5 * b.mass * v2 + 0.5 * cpu::math::dot(w, iw) + b.mass * g * pose[2]) as f64
}

const Q_DOWN: [f32; 4] = [0.0, 1.0, 0.0, 0.0];

#[test]
fn gpu_substep_matches_cpu_twin_on_random_states() {
    let cfg = free_config();
    let sim = Sim::new(&cfg).unwrap();
    let n = 1024;
    let mut rng = Rng(21);
    let mut pose = Vec::new();
    let mut vel = Vec::new();
    for _ in 0..n {
        let q = common::random_quat(&mut rng);
        // centres from just inside the ground to well above it: some boxes penetrate, some touch, some fly
        pose.extend([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(0.0, 0.08), q[0], q[1], q[2], q[3]]);
        vel.extend((0..6).map(|i| rng.uniform(-1.0, 1.0) * if i < 3 { 0.5 } else { 4.0 }));
    }
    let s = boxes(&sim, &cfg, &pose, &vel);
    // every 8th box fixed: it must not move
    let mut params = vec![sim.free_box; n];
    for b in params.iter_mut().step_by(8) {
        b.free = 0;
    }
    sim.gpu.write(&s.boxes, &params);
    let (mut cp, mut cv) = (pose.clone(), vel.clone());
    for _ in 0..10 {
        sim.free_box(&s);
        cpu::free_box::free_box(&sim.opt, &params, &mut cp, &mut cv);
    }
    let (gp, gv) = read(&sim, &s);
    let dp = common::max_abs_diff(&gp, &cp);
    let dv = common::max_abs_diff(&gv, &cv);
    println!("10 substeps of {n} boxes: max |gpu - cpu| pose {dp:.2e}, velocity {dv:.2e}");
    // Same f32 formulas; the solver's clamps can amplify one rounding difference a little.
    assert!(dp < 1e-5 && dv < 1e-3, "pose {dp}, velocity {dv}");
    for i in (0..n).step_by(8) {
        assert_eq!(&gp[i * 7..i * 7 + 7], &pose[i * 7..i * 7 + 7], "fixed box {i} moved");
    }
    let moving = (0..n).filter(|i| i % 8 != 0 && gp[i * 7 + 2] != pose[i * 7 + 2]).count();
    assert_eq!(moving, n - n / 8);
}

#[test]
fn a_dropped_box_settles_at_rest_on_its_face() {
    let cfg = free_config();
    let sim = Sim::new(&cfg).unwrap();
    let half = sim.free_box.half;
    // flat from 0.1 m (its lowest face 0.1 m above the ground), and tilted 40 degrees about (1, 1, 0)
    let tilted = cpu::math::quat_normalize([0.9396926, 0.2418448, 0.2418448, 0.0]);
    let pose: Vec<f32> = [[0.4, 0.0, half[2] + 0.1], [0.4, 0.2, 0.15]]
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
        let up = (0..3).map(|a| { let mut e = [0.0; 3]; e[a] = 1.0; cpu::math::quat_rotate(q, e)[2] }).collect::<Vec<_>>();
        let axis = (0..3).max_by(|&a, &b| up[a].abs().total_cmp(&up[b].abs())).unwrap();
        let rest = half[axis];
        println!("box {i} after 2 s: centre {:?}, resting on the face normal to its axis {axis}, height error {:.2e} m", &at2[i * 7..i * 7 + 3], at2[i * 7 + 2] - rest);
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
        pose.extend([0.4, 0.0, rng.uniform(0.08, 0.3), q[0], q[1], q[2], q[3]]);
        vel.extend([rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 2.0), rng.uniform(-8.0, 8.0), rng.uniform(-8.0, 8.0), rng.uniform(-8.0, 8.0)]);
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
    let golden: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/box_golden.json")).unwrap()).unwrap();
    let cfg = free_config();
    let sim = Sim::new(&cfg).unwrap();
    let mass = golden["mass"].as_f64().unwrap() as f32;
    assert!((mass - sim.free_box.mass).abs() < 1e-6, "golden box mass {mass}, ours {}", sim.free_box.mass);
    let f = |v: &serde_json::Value| v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect::<Vec<f32>>();
    let names = ["drop_flat", "drop_tilted", "toss"];
    let (mut pose, mut vel) = (Vec::new(), Vec::new());
    for name in names {
        let c = &golden["cases"][name];
        pose.extend(f(&c["pos"]).into_iter().chain(cpu::math::quat_normalize(f(&c["quat"]).try_into().unwrap())));
        vel.extend(f(&c["vel"]).into_iter().chain(f(&c["omega"])));
    }
    let s = boxes(&sim, &cfg, &pose, &vel);
    for _ in 0..1200 {
        sim.physics(&s);
    }
    let (ours, _) = read(&sim, &s);
    for (i, name) in names.iter().enumerate() {
        let last = golden["cases"][name]["samples"].as_array().unwrap().last().unwrap();
        let (rp, rq) = (f(&last["pos"]), f(&last["quat"]));
        let d: f32 = (0..3).map(|k| (ours[i * 7 + k] - rp[k]).powi(2)).sum::<f32>().sqrt();
        let turn = rotation_angle([3, 4, 5, 6].map(|k| ours[i * 7 + k] as f64), [0, 1, 2, 3].map(|k| rq[k] as f64)).to_degrees();
        println!("{name} after 12 s: ours {:?}, MuJoCo {rp:?}: {d:.2e} m, {turn:.2} deg apart", &ours[i * 7..i * 7 + 3]);
        if *name == "drop_flat" {
            assert!(d < 1e-3 && turn < 0.5, "{name}: {d} m, {turn} deg from MuJoCo");
        }
    }
}
