//! `cargo bench`: one control step of the physics (substeps + kinematics + Jacobian) on the GPU, with
//! the GPU work finished before the clock stops, for 256 .. 8192 environments; and the single-thread
//! CPU twin at 256 for the ratio. `grasp-gpu bench physics` prints the same as env-steps per second.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use grasp_gpu::config::Config;
use grasp_gpu::cpu;
use grasp_gpu::sim::Sim;

const HOME: [f32; 9] = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785, 0.04, 0.04];

fn inputs(n: usize) -> (Vec<f32>, Vec<f32>) {
    let qpos: Vec<f32> = HOME.repeat(n);
    let ctrl = qpos.iter().enumerate().map(|(i, q)| q + 0.3 * ((i as f32) * 0.7).sin()).collect();
    (qpos, ctrl)
}

fn physics(c: &mut Criterion) {
    let sim = Sim::new(&Config::default()).expect("a GPU adapter (or lavapipe)");
    let mut g = c.benchmark_group("physics_step");
    g.sample_size(10);
    for n in [256, 1024, 2048, 8192] {
        let (qpos, ctrl) = inputs(n);
        let state = sim.state(n);
        state.set_qpos(sim.gpu, &qpos);
        state.set_ctrl(sim.gpu, &ctrl);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::new("gpu", n), &n, |b, _| {
            b.iter(|| {
                sim.step(&state);
                sim.gpu.sync().unwrap();
            })
        });
    }
    let n = 256;
    let (mut q, ctrl) = inputs(n);
    let m = &sim.model;
    let mut v = vec![0.0; q.len()];
    let (mut qm, mut bias) = (vec![0.0; n * m.nv * m.nv], vec![0.0; n * m.nv]);
    g.throughput(Throughput::Elements(n as u64));
    g.bench_function(BenchmarkId::new("cpu_twin_dynamics", n), |b| {
        b.iter(|| {
            for _ in 0..sim.substeps {
                let out = cpu::dynamics::Outputs { qm: &mut qm, qfrc_bias: &mut bias };
                cpu::dynamics::dynamics(&m.bodies, &m.dofs, &sim.opt, &mut q, &mut v, &ctrl, out);
            }
        })
    });
    g.finish();
}

criterion_group!(benches, physics);
criterion_main!(benches);
