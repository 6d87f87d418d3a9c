//! Kinematics and the hand Jacobian on the GPU: against the CPU twins, and against MuJoCo.

mod common;

use common::{max_abs_diff, model, random_qpos, rotation_angle};
use grasp_gpu::config::Config;
use grasp_gpu::sim::{Sim, State};
use grasp_gpu::twin;

/// Pre-fills every output with NaN, so a slot the kernels forget to write fails the comparison.
fn poison(sim: &Sim, s: &State) {
    let nan = |n: usize| vec![f32::NAN; n];
    let (nb, nv) = (sim.model.n_body(), sim.model.nv);
    sim.gpu.write(&s.xpos, &nan(s.n_env * nb * 3));
    sim.gpu.write(&s.xquat, &nan(s.n_env * nb * 4));
    sim.gpu.write(&s.hand_jac, &nan(s.n_env * 6 * nv));
}

#[test]
fn gpu_matches_cpu_twin_on_4096_random_configurations() {
    let sim = Sim::from_model(model(), &Config::default()).unwrap();
    let m = &sim.model;
    let n = 4096;
    let qpos = random_qpos(m, n, 7);
    let state = sim.state(n).unwrap();
    state.set_qpos(sim.gpu, &qpos);
    poison(&sim, &state);
    sim.forward(&state);
    let gpu = state.read(sim.gpu).unwrap();

    let mut xpos = vec![0.0; n * m.n_body() * 3];
    let mut xquat = vec![0.0; n * m.n_body() * 4];
    let mut jac = vec![0.0; n * 6 * m.nv];
    twin::kinematics::kinematics(&m.bodies, m.nq, &qpos, &mut xpos, &mut xquat);
    twin::jacobian::jacobian(&m.bodies, m.nv, m.hand, &xpos, &xquat, &mut jac);

    // Same f32 formulas in the same order; only sin/cos differ (the driver's vs Rust's libm, a few
    // ulps), which ten chained transforms of ~1 m lever arms grow to ~1e-6.
    let tol = 1e-5;
    let (dp, dq, dj) = (max_abs_diff(&gpu.xpos, &xpos), max_abs_diff(&gpu.xquat, &xquat), max_abs_diff(&gpu.hand_jacobian, &jac));
    assert!(dp < tol && dq < tol && dj < tol, "xpos {dp:e}, xquat {dq:e}, jacobian {dj:e}");
}

#[derive(serde::Deserialize)]
struct Pose {
    pos: [f64; 3],
    quat: [f64; 4],
}

#[derive(serde::Deserialize)]
struct Case {
    qpos: Vec<f32>,
    links: std::collections::HashMap<String, Pose>,
    hand_jacobian: Vec<Vec<f64>>,
}

#[derive(serde::Deserialize)]
struct Golden {
    cases: Vec<Case>,
}

#[test]
fn gpu_kinematics_match_mujoco_goldens() {
    // tests/data/kinematics_golden.json: tools/mujoco_ref.py goldens, MuJoCo on the reference model.
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/kinematics_golden.json")).unwrap();
    let golden: Golden = serde_json::from_str(&text).unwrap();
    let sim = Sim::from_model(model(), &Config::default()).unwrap();
    let m = &sim.model;
    let n = golden.cases.len();
    assert!(n >= 32, "golden file too small");
    let qpos: Vec<f32> = golden.cases.iter().flat_map(|c| c.qpos.iter().copied()).collect();
    let state = sim.state(n).unwrap();
    state.set_qpos(sim.gpu, &qpos);
    poison(&sim, &state);
    sim.forward(&state);
    let f = state.read(sim.gpu).unwrap();

    // f32 on the GPU against f64 in MuJoCo: one rounding of ~6e-8 per operation over a chain of ten
    // transforms with lever arms under 1.2 m stays below 1e-6; 1e-5 leaves room for the trig.
    let tol = 1e-5;
    let (mut dpos, mut drot, mut djac) = (0f64, 0f64, 0f64);
    for (i, c) in golden.cases.iter().enumerate() {
        for (name, b) in [("hand", m.hand), ("left_finger", m.left_finger), ("right_finger", m.right_finger)] {
            let o = i * m.n_body() + b;
            let p = &c.links[name];
            for k in 0..3 {
                dpos = dpos.max((f.xpos[o * 3 + k] as f64 - p.pos[k]).abs());
            }
            let q: [f64; 4] = std::array::from_fn(|k| f.xquat[o * 4 + k] as f64);
            drot = drot.max(rotation_angle(q, p.quat));
        }
        for (r, row) in c.hand_jacobian.iter().enumerate() {
            for (d, v) in row.iter().enumerate() {
                let ours = f.hand_jacobian[(i * 6 + r) * m.nv + d] as f64;
                djac = djac.max(if ours.is_nan() { f64::INFINITY } else { (ours - v).abs() });
            }
        }
    }
    assert!(dpos < tol, "link position differs from MuJoCo by {dpos:e} m");
    assert!(drot < tol, "link orientation differs from MuJoCo by {drot:e} rad");
    assert!(djac < tol, "hand Jacobian differs from MuJoCo by {djac:e}");
}
