// The per-step action IK: action (hand delta position, delta rotation) -> joint position targets
// q + dq by one damped-least-squares step; the fingers get the gripper target.
// CPU twin: src/cpu/ik.rs (ik_step). Dispatcher: src/sim/ik.rs.
//
// | binding | name   | shape         | meaning                                   | unit    |
// |---------|--------|---------------|-------------------------------------------|---------|
// | 0       | dims   | Dims          | n_env, n_body, nq, nv, body = hand        |         |
// | 1       | bodies | (n_body) Body | the model                                 |         |
// | 2       | opt    | IkOpt         | damping, action_scale, gripper, fingers   |         |
// | 3       | qpos   | (n_env, nq)   | joint positions (in)                      | rad, m  |
// | 4       | action | (n_env, 6)    | policy output, scaled by action_scale     | 1       |
// | 5       | ctrl   | (n_env, nv)   | PD targets (out)                          | rad, m  |
// Bindings 0 to 3 are declared by the includes (shared/tree.wgsl, shared/dls.wgsl).

//!include shared/dls.wgsl

@group(0) @binding(4) var<storage, read_write> action: array<f32>;
@group(0) @binding(5) var<storage, read_write> ctrl: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let env = gid.x;
    if !ik_begin(env) {
        return;
    }
    tree_fk();
    tree_jacobian(dims.body, xp[dims.body]);
    var dx: array<f32, 6>;
    for (var a = 0u; a < 6u; a++) {
        dx[a] = action[env * 6u + a] * opt.action_scale;
    }
    dls(dx, opt.damping);
    for (var i = 0u; i < n_dof(); i++) {
        var t = q[i] + dq[i];
        if i == opt.finger0 || i == opt.finger1 {
            t = opt.gripper;
        }
        ctrl[env * dims.nv + i] = t;
    }
}
