// The smooth dynamics of one physics substep of the articulated arm, one thread per environment:
// kinematics, mass matrix (composite rigid bodies, with armature), bias forces (gravity, Coriolis and
// centrifugal, by recursive Newton-Euler), PD actuators with force limits, joint damping, then
// MuJoCo's implicitfast velocity: (M + h (damping + kv of unsaturated actuators)) qacc = f,
// qvel_smooth = qvel + h qacc. The state is not changed: solve.wgsl adds joint limits and contacts
// to that velocity and steps qpos.
// CPU twin: src/twin/dynamics.rs. Dispatcher: src/sim/dynamics.rs, which also writes this stage's
// `fn main` for the model's tree (every body, parent and dof a literal, so that the per-thread values
// stay in registers: see there) and appends it to this file. What is here is the part that does not
// depend on the tree: the bindings and the per-body and per-dof formulas it calls.
//
// | binding | name        | shape           | meaning                                       | unit       |
// |---------|-------------|-----------------|-----------------------------------------------|------------|
// | 0       | dims        | Dims            | n_env, n_body, nq, nv                         |            |
// | 1       | bodies      | (n_body) Body   | the model                                     |            |
// | 2       | dofs        | (nv) Dof        | limits, armature, damping, PD gains           |            |
// | 3       | opt         | Opt             | gravity, substep                              | m/s^2, s   |
// | 4       | qpos        | (n_env, nq)     | joint positions (in)                          | rad, m     |
// | 5       | qvel        | (n_env, nv)     | joint velocities (in)                         | rad/s, m/s |
// | 6       | ctrl        | (n_env, nv)     | PD position targets (in)                      | rad, m     |
// | 7       | qm          | (n_env, nv, nv) | mass matrix incl. armature, at the input      | kg m^2, kg |
// | 8       | qfrc_bias   | (n_env, nv)     | bias forces at the input state (out)          | N m, N     |
// | 9       | qvel_smooth | (n_env, nv)     | the new velocity without constraints (out)    | rad/s, m/s |
// | 10      | qld         | (n_env, nv, nv) | Cholesky factor of M + h(D + Kv), lower (out) |            |

//!include shared/quat.wgsl
//!include shared/model.wgsl

@group(0) @binding(0) var<storage, read_write> dims: Dims;
@group(0) @binding(1) var<storage, read_write> bodies: array<Body>;
@group(0) @binding(2) var<storage, read_write> dofs: array<Dof>;
@group(0) @binding(3) var<storage, read_write> opt: Opt;
@group(0) @binding(4) var<storage, read_write> qpos: array<f32>;
@group(0) @binding(5) var<storage, read_write> qvel: array<f32>;
@group(0) @binding(6) var<storage, read_write> ctrl: array<f32>;
@group(0) @binding(7) var<storage, read_write> qm: array<f32>;
@group(0) @binding(8) var<storage, read_write> qfrc_bias: array<f32>;
@group(0) @binding(9) var<storage, read_write> qvel_smooth: array<f32>;
@group(0) @binding(10) var<storage, read_write> qld: array<f32>;

const IDENTITY = mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0));

// Body b's inertia about its centre of mass in world axes, at world orientation r.
fn body_inertia(b: u32, r: vec4<f32>) -> mat3x3<f32> {
    let rm = mat3x3<f32>(quat_rotate(r, vec3<f32>(1.0, 0.0, 0.0)), quat_rotate(r, vec3<f32>(0.0, 1.0, 0.0)), quat_rotate(r, vec3<f32>(0.0, 0.0, 1.0)));
    let d = bodies[b].inertia.xyz;
    let o = bodies[b].inertia_off.xyz; // ixy, ixz, iyz
    let ib = mat3x3<f32>(vec3<f32>(d.x, o.x, o.y), vec3<f32>(o.x, d.y, o.z), vec3<f32>(o.y, o.z, d.z));
    return rm * ib * transpose(rm);
}

// Dof i's PD actuator at position target c, state (q, qd), bias force `bias`: x is the force less
// damping and bias (the velocity solve's right-hand side), y what the implicit velocity terms add to
// the diagonal of M, per unit h.
fn actuate(i: u32, c: f32, q: f32, qd: f32, bias: f32) -> vec2<f32> {
    let dof = dofs[i];
    var goal = c;
    if dof.range.x <= dof.range.y {
        goal = clamp(goal, dof.range.x, dof.range.y);
    }
    let u = dof.kp * (goal - q) - dof.kv * qd;
    // A clamped actuator's force does not change with velocity: then its kv is not implicit
    // (as in MuJoCo's implicitfast, which skips the derivative of a saturated actuator).
    let saturated = dof.force_limit > 0.0 && abs(u) >= dof.force_limit;
    let uc = select(u, clamp(u, -dof.force_limit, dof.force_limit), dof.force_limit > 0.0);
    return vec2<f32>(uc - dof.damping * qd - bias, dof.damping + select(dof.kv, 0.0, saturated));
}
