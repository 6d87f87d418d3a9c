//! One device for our kernels and Burn: kernel output is a Burn tensor in place, and a Burn tensor is
//! a kernel input in place, with no host round trip either way.

mod common;

use burn::tensor::{Tensor, TensorData};
use common::{max_abs_diff, model, random_qpos};
use grasp_gpu::config::Config;
use grasp_gpu::sim::Sim;
use grasp_gpu::twin;

fn cpu_xpos(sim: &Sim, qpos: &[f32]) -> Vec<f32> {
    let m = &sim.model;
    let n = qpos.len() / m.nq;
    let (mut xpos, mut xquat) = (vec![0.0; n * m.n_body() * 3], vec![0.0; n * m.n_body() * 4]);
    twin::kinematics::kinematics(&m.bodies, m.nq, qpos, &mut xpos, &mut xquat);
    xpos
}

#[test]
fn burn_tensor_aliases_the_buffer_a_kernel_writes() {
    let sim = Sim::from_model(model(), &Config::default()).unwrap();
    let n = 256;
    let state = sim.state(n).unwrap();
    // The tensor is made before the kernel runs: if Burn held a copy, it would never see the output.
    let xpos: Tensor<3> = state.xpos_tensor(sim.gpu);
    assert_eq!(xpos.device(), sim.gpu.device);
    for seed in [1, 2] {
        let qpos = random_qpos(&sim.model, n, seed);
        state.set_qpos(sim.gpu, &qpos);
        sim.forward(&state);
        // A Burn op on the kernel's output, then one readback of Burn's result.
        let doubled = (xpos.clone() * 2.0).into_data().try_to_vec::<f32>().unwrap();
        let want: Vec<f32> = cpu_xpos(&sim, &qpos).iter().map(|x| x * 2.0).collect();
        assert!(max_abs_diff(&doubled, &want) < 2e-5, "seed {seed}");
    }
}

#[test]
fn kernel_reads_a_burn_tensor_in_place() {
    let sim = Sim::from_model(model(), &Config::default()).unwrap();
    let m = &sim.model;
    let n = 256;
    let base = random_qpos(m, n, 3);
    // qpos computed by Burn on the device (a blend towards the range midpoints), never uploaded by us.
    let mid: Vec<f32> = (0..n).flat_map(|_| m.dofs.iter().map(|d| 0.5 * (d.range[0] + d.range[1]))).collect();
    let dev = &sim.gpu.device;
    let t = |v: &[f32]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [n, m.nq]), dev);
    let qpos_t = t(&base) * 0.75 + t(&mid) * 0.25;
    let qpos_host = qpos_t.clone().into_data().try_to_vec::<f32>().unwrap();

    let mut state = sim.state(n).unwrap();
    state.qpos = sim.gpu.handle(qpos_t);
    sim.forward(&state);
    let got = sim.gpu.read::<f32>(&state.xpos).unwrap();
    assert!(max_abs_diff(&got, &cpu_xpos(&sim, &qpos_host)) < 1e-5);
}
