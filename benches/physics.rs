//! `cargo bench`: one control step of the physics (substeps + kinematics + Jacobian) on the GPU, with
//! the GPU work finished before the clock stops, for 256 .. 8192 environments; and the single-thread
//! CPU twin at 256 for the ratio. `grasp-gpu bench physics` prints the same as env-steps per second.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use grasp_gpu::config::Config;
use grasp_gpu::sim::Sim;
use grasp_gpu::twin;

fn physics(c: &mut Criterion) {
    let cfg = Config::default();
    let sim = Sim::new(&cfg).expect("a GPU adapter (or lavapipe)");
    let inputs = |n: usize| {
        let qpos = cfg.control.default_qpos.repeat(n);
        let ctrl = grasp_gpu::sim::bench_targets(&qpos);
        (qpos, ctrl)
    };
    let mut g = c.benchmark_group("physics_step");
    g.sample_size(10);
    for n in [256, 1024, 2048, 8192] {
        let (qpos, ctrl) = inputs(n);
        let state = sim.state(n).unwrap();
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
    let (q, ctrl) = inputs(n);
    let m = &sim.model;
    let mut p = twin::physics::Physics::new(m, sim.free_box, n);
    p.qpos = q;
    p.ctrl = ctrl;
    let geoms = m.moving_collision_geoms();
    g.throughput(Throughput::Elements(n as u64));
    g.bench_function(BenchmarkId::new("cpu_twin_physics", n), |b| {
        b.iter(|| {
            for _ in 0..sim.substeps {
                p.substep(m, &geoms, &sim.opt, sim.contacts);
            }
        })
    });
    g.finish();
}

criterion_group!(benches, physics);
criterion_main!(benches);
