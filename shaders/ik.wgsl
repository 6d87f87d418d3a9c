// The per-step action IK: action (hand delta position, delta rotation) -> joint position targets
// q + dq by one damped-least-squares step; the fingers get the gripper target.
// CPU twin: src/twin/ik.rs (ik_step). Dispatcher: src/sim/ik.rs, which writes this stage's `fn main`
// for the model's tree (src/sim/tree.rs says why) and appends it to the bindings here.
//
// | binding | name   | shape         | meaning                                   | unit    |
// |---------|--------|---------------|-------------------------------------------|---------|
// | 0       | dims   | Dims          | n_env, n_body, nq, nv, body = hand        |         |
// | 1       | bodies | (n_body) Body | the model                                 |         |
// | 2       | opt    | IkOpt         | damping, action_scale, gripper, fingers   |         |
// | 3       | qpos   | (n_env, nq)   | joint positions (in)                      | rad, m  |
// | 4       | action | (n_env, 6)    | policy output, scaled by action_scale     | 1       |
// | 5       | ctrl   | (n_env, nv)   | PD targets (out)                          | rad, m  |
// Bindings 0 to 3 are declared by the include (shared/ik.wgsl).

//!include shared/ik.wgsl

@group(0) @binding(4) var<storage, read_write> action: array<f32>;
@group(0) @binding(5) var<storage, read_write> ctrl: array<f32>;
