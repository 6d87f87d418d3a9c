//! Dynamics on the GPU: against the CPU twin on random states, and against MuJoCo (mass matrix, bias
//! forces, and 1 s PD trajectories).

mod common;

use common::{Rng, max_abs_diff, model, random_qpos};
use grasp_gpu::config::Config;
use grasp_gpu::model::{BodyDesc, JointDesc, JointKind, Model};
use grasp_gpu::sim::Sim;
use grasp_gpu::twin;

fn sim() -> Sim {
    Sim::from_model(model(), &Config::default()).unwrap()
}

#[derive(serde::Deserialize)]
struct MassCase {
    qpos: Vec<f32>,
    qvel: Vec<f32>,
    #[serde(rename = "qM")]
    qm: Vec<Vec<f64>>,
    qfrc_bias: Vec<f64>,
}

#[derive(serde::Deserialize)]
struct Trajectory {
    qpos0: Vec<f32>,
    ctrl: Vec<f32>,
    qpos: Vec<Vec<f64>>,
    hand_pos: Vec<[f64; 3]>,
}

#[derive(serde::Deserialize)]
struct Golden {
    mass: Vec<MassCase>,
    trajectories: Vec<Trajectory>,
}

fn golden() -> Golden {
    // tools/mujoco_ref.py goldens: MuJoCo on the reference model with per-dof PD actuators.
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/dynamics_golden.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// Largest |ours - theirs| / max(|theirs| over the case, 1): relative to the case's scale, so tiny
/// off-diagonal entries are not judged on their own few digits.
fn rel_err(ours: &[f32], theirs: &[f64]) -> f64 {
    let scale = theirs.iter().fold(1e-9f64, |m, v| m.max(v.abs()));
    ours.iter().zip(theirs).map(|(a, b)| if a.is_nan() { f64::INFINITY } else { (*a as f64 - b).abs() / scale }).fold(0.0, f64::max)
}

#[test]
fn mass_matrix_and_bias_forces_match_mujoco() {
    let g = golden();
    let sim = sim();
    let (n, nv) = (g.mass.len(), sim.model.nv);
    let s = sim.state(n).unwrap();
    s.set_qpos(sim.gpu, &g.mass.iter().flat_map(|c| c.qpos.clone()).collect::<Vec<_>>());
    s.set_qvel(sim.gpu, &g.mass.iter().flat_map(|c| c.qvel.clone()).collect::<Vec<_>>());
    sim.gpu.write(&s.qm, &vec![f32::NAN; n * nv * nv]);
    sim.gpu.write(&s.qfrc_bias, &vec![f32::NAN; n * nv]);
    sim.dynamics(&s); // qm and qfrc_bias are those of the state before the substep
    let qm: Vec<f32> = sim.gpu.read(&s.qm).unwrap();
    let bias: Vec<f32> = sim.gpu.read(&s.qfrc_bias).unwrap();
    // f32 against f64: ~1e-7 relative per operation over sums of ~100 terms.
    let (mut em, mut eb) = (0f64, 0f64);
    for (i, c) in g.mass.iter().enumerate() {
        let flat: Vec<f64> = c.qm.iter().flatten().copied().collect();
        em = em.max(rel_err(&qm[i * nv * nv..][..nv * nv], &flat));
        eb = eb.max(rel_err(&bias[i * nv..][..nv], &c.qfrc_bias));
    }
    eprintln!("vs MuJoCo: mass matrix {em:e}, bias {eb:e} (relative)");
    assert!(em < 1e-4, "mass matrix relative error {em:e}");
    assert!(eb < 1e-4, "bias force relative error {eb:e}");
}

/// Random states, some near or past the joint limits, targets inside and outside the ranges (so
/// actuators saturate and limits engage).
fn random_batch(sim: &Sim, n: usize, seed: u64) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut rng = Rng(seed);
    let qpos = random_qpos(&sim.model, n, seed);
    let qvel: Vec<f32> = (0..n * sim.model.nv).map(|_| rng.uniform(-2.0, 2.0)).collect();
    let ctrl: Vec<f32> = qpos.iter().map(|q| q + rng.uniform(-0.5, 0.5)).collect();
    (qpos, qvel, ctrl)
}

/// One substep of the smooth dynamics of 2048 random states on the GPU and in the CPU twin.
fn gpu_matches_twin(sim: &Sim) {
    let m = &sim.model;
    let (n, nv) = (2048, m.nv);
    let (qpos, qvel, ctrl) = random_batch(sim, n, 11);
    let s = sim.state(n).unwrap();
    s.set_qpos(sim.gpu, &qpos);
    s.set_qvel(sim.gpu, &qvel);
    s.set_ctrl(sim.gpu, &ctrl);
    for b in [&s.qm, &s.qld] {
        sim.gpu.write(b, &vec![f32::NAN; n * nv * nv]);
    }
    for b in [&s.qfrc_bias, &s.qvel_smooth] {
        sim.gpu.write(b, &vec![f32::NAN; n * nv]);
    }
    sim.dynamics(&s);
    let read = |b| -> Vec<f32> { sim.gpu.read(b).unwrap() };
    let (gm, gb, gv, gl) = (read(&s.qm), read(&s.qfrc_bias), read(&s.qvel_smooth), read(&s.qld));
    assert_eq!((read(&s.qpos), read(&s.qvel)), (qpos.clone(), qvel.clone()), "the smooth dynamics leave the state as it is");

    let (mut qm, mut bias, mut vs, mut ld) = (vec![0.0; n * nv * nv], vec![0.0; n * nv], vec![0.0; n * nv], vec![0.0; n * nv * nv]);
    let out = twin::dynamics::Outputs { qm: &mut qm, qfrc_bias: &mut bias, qvel_smooth: &mut vs, qld: &mut ld };
    twin::dynamics::dynamics(&m.bodies, &m.dofs, &sim.opt, &qpos, &qvel, &ctrl, out);
    // Same f32 formulas; sums and the Cholesky solve may round differently (FMA on the GPU), and the
    // solve divides by h = 0.005 s worth of inertia: velocities agree to ~1e-4 rad/s.
    let e = [max_abs_diff(&gm, &qm), max_abs_diff(&gb, &bias), max_abs_diff(&gv, &vs), max_abs_diff(&gl, &ld)];
    eprintln!("GPU vs twin, one substep of {n} envs: qm {:e}, qfrc_bias {:e}, qvel_smooth {:e}, qld {:e}", e[0], e[1], e[2], e[3]);
    assert!(e[0] < 1e-4 && e[1] < 1e-3 && e[3] < 1e-4, "qm {:e}, qfrc_bias {:e}, qld {:e}", e[0], e[1], e[3]);
    assert!(e[2] < 1e-3, "qvel_smooth {:e}", e[2]);
}

#[test]
fn gpu_smooth_dynamics_match_cpu_twin_on_random_states() {
    gpu_matches_twin(&sim());
}

/// The shader's entry point is written for the model's tree (src/sim/dynamics.rs): on a tree with a
/// branch (a hinge on link3 carrying a slide, after the fingers), whose dofs are not one chain, it
/// still computes what the twin's generic walks do.
#[test]
fn gpu_smooth_dynamics_match_cpu_twin_on_a_branched_tree() {
    let mut cfg = Config::default();
    let mut desc = model().desc;
    let link3 = desc.body("link3").unwrap();
    let body = |name: &str, parent: usize, kind: JointKind, axis: [f64; 3], range: [f64; 2]| BodyDesc {
        name: name.into(),
        parent: Some(parent),
        pos: [0.06, -0.02, 0.1],
        quat: [0.96, 0.0, 0.28, 0.0],
        joint: Some(JointDesc { name: format!("{name}_joint"), kind, axis, range: Some(range) }),
        mass: 0.7,
        com: [0.02, 0.01, 0.05],
        inertia: [3e-3, 2e-3, 1e-3, 2e-4, -1e-4, 1e-4],
        collision: Vec::new(),
        visual: Vec::new(),
    };
    desc.bodies.push(body("side", link3, JointKind::Hinge, [0.0, 0.6, 0.8], [-1.0, 1.0]));
    desc.bodies.push(body("side_tip", desc.bodies.len() - 1, JointKind::Slide, [1.0, 0.0, 0.0], [0.0, 0.05]));
    for (v, x) in [(&mut cfg.control.kp, 50.0), (&mut cfg.control.kv, 5.0), (&mut cfg.control.force_limit, 20.0)] {
        v.extend([x, x]);
    }
    let sim = Sim::from_model(Model::from_desc(desc, &cfg).unwrap(), &cfg).unwrap();
    assert_eq!((sim.model.n_body(), sim.model.nv), (13, 11));
    gpu_matches_twin(&sim);
}

#[test]
fn pd_trajectories_match_mujoco_for_one_second() {
    let g = golden();
    // The goldens are MuJoCo's with contacts off (tools/mujoco_ref.py goldens).
    let mut cfg = Config::default();
    cfg.sim.contacts = false;
    let sim = Sim::from_model(model(), &cfg).unwrap();
    let m = &sim.model;
    let (n, nq) = (g.trajectories.len(), m.nq);
    assert!(n >= 20);
    let s = sim.state(n).unwrap();
    s.set_qpos(sim.gpu, &g.trajectories.iter().flat_map(|t| t.qpos0.clone()).collect::<Vec<_>>());
    s.set_ctrl(sim.gpu, &g.trajectories.iter().flat_map(|t| t.ctrl.clone()).collect::<Vec<_>>());
    sim.forward(&s);
    let (mut dq, mut dp) = (0f64, 0f64);
    for step in 0..=100 {
        if step > 0 {
            sim.step(&s);
        }
        let f = s.read(sim.gpu).unwrap();
        for (i, t) in g.trajectories.iter().enumerate() {
            for k in 0..nq {
                dq = dq.max((f.qpos[i * nq + k] as f64 - t.qpos[step][k]).abs());
            }
            let o = (i * m.n_body() + m.hand) * 3;
            for k in 0..3 {
                dp = dp.max((f.xpos[o + k] as f64 - t.hand_pos[step][k]).abs());
            }
        }
    }
    eprintln!("vs MuJoCo over {n} trajectories of 100 steps: qpos {dq:e}, hand {dp:e} m");
    assert!(dq < 1e-3, "qpos differs from MuJoCo by {dq:e}");
    assert!(dp < 1e-3, "hand position differs from MuJoCo by {dp:e} m");
}

#[test]
fn joint_limits_stop_the_arm_and_recover_violations() {
    let sim = sim();
    let m = &sim.model;
    let nv = m.nv;
    // env 2i: dof i one centimetre below its upper limit, thrown at it at 3 rad/s (or m/s) with the
    // PD holding the start; env 2i+1: dof i 0.05 past its lower limit at rest.
    let mut home = Config::default().control.default_qpos;
    home[7..].fill(0.02); // fingers off their limit
    let n = 2 * nv;
    let (mut qpos, mut qvel) = (Vec::new(), vec![0.0f32; n * nv]);
    for i in 0..nv {
        let rg = m.dofs[i].range;
        let mut a = home.clone();
        a[i] = rg[1] - 0.01;
        qvel[2 * i * nv + i] = 3.0;
        let mut b = home.clone();
        b[i] = rg[0] - 0.05;
        qpos.extend(a);
        qpos.extend(b);
    }
    let s = sim.state(n).unwrap();
    s.set_qpos(sim.gpu, &qpos);
    s.set_qvel(sim.gpu, &qvel);
    s.set_ctrl(sim.gpu, &qpos);
    let mut worst_over = 0f32;
    for _ in 0..50 {
        sim.step(&s);
        let q: Vec<f32> = sim.gpu.read(&s.qpos).unwrap();
        for i in 0..nv {
            worst_over = worst_over.max(q[2 * i * nv + i] - m.dofs[i].range[1]);
        }
    }
    let q: Vec<f32> = sim.gpu.read(&s.qpos).unwrap();
    assert!(worst_over < 1e-4, "a joint passed its upper limit by {worst_over}");
    for i in 0..nv {
        let v = q[(2 * i + 1) * nv + i];
        assert!(v > m.dofs[i].range[0] - 1e-3, "dof {i} still {} below its lower limit after 0.5 s", m.dofs[i].range[0] - v);
    }
}
