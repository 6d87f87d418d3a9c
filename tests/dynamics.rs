//! Dynamics on the GPU: against the CPU twin on random states, and against MuJoCo (mass matrix, bias
//! forces, and 1 s PD trajectories).

mod common;

use common::{Rng, max_abs_diff, model, random_qpos};
use grasp_gpu::config::Config;
use grasp_gpu::cpu;
use grasp_gpu::sim::Sim;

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
    let s = sim.state(n);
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
    assert!(em < 1e-4, "mass matrix relative error {em:e}");
    assert!(eb < 1e-4, "bias force relative error {eb:e}");
}
