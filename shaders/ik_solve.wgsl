// The full IK: joint positions that put the hand at a target pose, by damped least squares iterated
// from the current configuration within the joint limits; converged when the position error is below
// pos_tol and the rotation error below rot_tol, else flagged after max_iter iterations.
// CPU twin: src/twin/ik.rs (ik_solve). Dispatcher: src/sim/ik.rs, which writes this stage's `fn main`
// for the model's tree (src/sim/tree.rs says why) and appends it to what is here.
//
// | binding | name      | shape         | meaning                                  | unit     |
// |---------|-----------|---------------|------------------------------------------|----------|
// | 0       | dims      | Dims          | n_env, n_body, nq, nv, body = hand       |          |
// | 1       | bodies    | (n_body) Body | the model                                |          |
// | 2       | opt       | IkOpt         | damping, max_iter, pos_tol, rot_tol      |          |
// | 3       | qpos      | (n_env, nq)   | start configuration (in)                 | rad, m   |
// | 4       | dofs      | (nv) Dof      | joint ranges                             |          |
// | 5       | goal      | (n_env, 7)    | hand position + quaternion (in)          | m, wxyz  |
// | 6       | solution  | (n_env, nq)   | joint positions reached (out)            | rad, m   |
// | 7       | converged | (n_env)       | 1 if within tolerance, else 0 (out)      |          |
// | 8       | ctrl      | (n_env, nv)   | PD targets: the solution, fingers at opt.gripper (out) | rad, m |
// Bindings 0 to 3 are declared by the include (shared/ik.wgsl).

//!include shared/ik.wgsl

@group(0) @binding(4) var<storage, read_write> dofs: array<Dof>;
@group(0) @binding(5) var<storage, read_write> goal: array<f32>;
@group(0) @binding(6) var<storage, read_write> solution: array<f32>;
@group(0) @binding(7) var<storage, read_write> converged: array<f32>;
@group(0) @binding(8) var<storage, read_write> ctrl: array<f32>;

// Largest hand motion asked of one iteration: keeps the linearisation honest far from the target.
const MAX_STEP_POS: f32 = 0.1;
const MAX_STEP_ROT: f32 = 0.5;

// Rotation vector (axis * angle, world) that turns `cur` into `want`.
fn rotation_error(want: vec4<f32>, cur: vec4<f32>) -> vec3<f32> {
    var e = quat_mul(want, quat_conj(cur));
    if e.x < 0.0 {
        e = -e;
    }
    let s = length(e.yzw);
    if s < 1e-12 {
        return 2.0 * e.yzw;
    }
    return e.yzw / s * (2.0 * atan2(s, e.x));
}

fn clamp_len(v: vec3<f32>, m: f32) -> vec3<f32> {
    let l = length(v);
    return select(v, v * (m / l), l > m);
}
