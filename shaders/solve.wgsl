// Constraint solver and integration, one thread per environment: joint limits and the contacts of
// collide.wgsl, solved together in joint space over the arm's dofs and the box's 6 (nv + 6 in all),
// then the step. CPU twin: src/twin/solve.rs. Dispatcher: src/sim/solve.rs, which writes this
// stage's `fn main` for the model's tree and MAX_CON (src/sim/tree.rs says why): every row's J and
// M^-1 J^T are named scalars there, one set per dof's limit and per contact slot, so the sweeps read
// them at constant offsets instead of from a scratch buffer. What is here is the part that does not
// depend on the tree: the bindings, the constants and the formulas the rows share.
//
// Each constraint is a row J of the velocity vector (arm qvel, then box linear and angular velocity,
// world). The unconstrained velocity is dynamics.wgsl's; its implicit mass matrix M + h(D + Kv)
// (factored there) and the box's mass and inertia give each row's response M^-1 J^T. Projected
// Gauss-Seidel on impulses, ITERS sweeps at most, the rows in this order:
// - joint limit (one per dof leaving its range): J qvel >= the velocity that stops at the limit, or
//   removes RECOVERY of a violation per substep;
// - per contact, its normal: relative velocity along the normal >= -gap / h when apart (speculative:
//   it may close the gap this substep but not cross it), >= RECOVERY depth / h when penetrating;
//   then its friction: two tangent rows in a circular cone |lambda_t| <= mu lambda_n.
// Limits and friction are hard, contact normals soft (IMPEDANCE); depth is recovered at a fixed
// rate rather than by MuJoCo's spring-damper reference. Warm start: each contact's impulses begin
// where the last substep's solve left those of the contact with its key (collide.wgsl; a new contact
// and the limits begin at 0). A held or resting contact changes little between substeps, so it
// starts near its solution and the sweeps of successive substeps add up: 8 warm sweeps hold a
// squeezed box as 16 cold ones did, at half the cost. Then qpos += h qvel, and the free box moves
// semi-implicitly with its angular momentum kept through the rotation (so a tumbling box gains no
// energy). A fixed box has infinite mass: it never moves.
//
// | binding | name        | shape            | meaning                                           | unit       |
// |---------|-------------|------------------|---------------------------------------------------|------------|
// | 0       | dims        | Dims             | n_env, n_body, nq, nv                             |            |
// | 1       | bodies      | (n_body) Body    | the model                                         |            |
// | 2       | dofs        | (nv) Dof         | joint ranges                                      |            |
// | 3       | opt         | Opt              | gravity, substep                                  | m/s^2, s   |
// | 4       | qpos        | (n_env, nq)      | joint positions (in, out)                         | rad, m     |
// | 5       | qvel        | (n_env, nv)      | joint velocities (out)                            | rad/s, m/s |
// | 6       | qvel_smooth | (n_env, nv)      | unconstrained new velocities (in)                 | rad/s, m/s |
// | 7       | qld         | (n_env, nv, nv)  | Cholesky factor of M + h(D + Kv), lower (in)      |            |
// | 8       | boxes       | (n_env) FreeBox  | mass, inertia, free                               |            |
// | 9       | box_pose    | (n_env, 7)       | centre + orientation (in, out)                    | m, wxyz    |
// | 10      | box_vel     | (n_env, 6)       | linear, then angular velocity, world (in, out)    | m/s, rad/s |
// | 11      | contacts    | (n_env, MAX_CON) | Contact (in)                                      |            |
// | 12      | ncon        | (n_env) u32      | valid contacts (in)                               |            |
// | 13      | impulse     | (n_env, MAX_CON) | Impulse: the last solve's, by contact (in, out)   | N s        |

//!include shared/quat.wgsl
//!include shared/model.wgsl

@group(0) @binding(0) var<storage, read_write> dims: Dims;
@group(0) @binding(1) var<storage, read_write> bodies: array<Body>;
@group(0) @binding(2) var<storage, read_write> dofs: array<Dof>;
@group(0) @binding(3) var<storage, read_write> opt: Opt;
@group(0) @binding(4) var<storage, read_write> qpos: array<f32>;
@group(0) @binding(5) var<storage, read_write> qvel: array<f32>;
@group(0) @binding(6) var<storage, read_write> qvel_smooth: array<f32>;
@group(0) @binding(7) var<storage, read_write> qld: array<f32>;
@group(0) @binding(8) var<storage, read_write> boxes: array<FreeBox>;
@group(0) @binding(9) var<storage, read_write> box_pose: array<f32>;
@group(0) @binding(10) var<storage, read_write> box_vel: array<f32>;
@group(0) @binding(11) var<storage, read_write> contacts: array<Contact>;
@group(0) @binding(12) var<storage, read_write> ncon: array<u32>;
@group(0) @binding(13) var<storage, read_write> impulse: array<Impulse>;

// Sweeps at most: where the gripper works the box, 16 cold sweeps took 1.7x as long as building the rows.
const ITERS: u32 = 8u;
// A sweep that changes no velocity by more than this (m/s, rad/s) ends the solve early.
const CONVERGED: f32 = 1e-5;
// Contact normals are soft, as MuJoCo's constraints: each normal impulse is regularised by
// R = A (1 - d) / d (A its effective inverse mass, d the impedance), which spreads a load evenly
// over the points of a face instead of wherever Gauss-Seidel happens to put it (a pad pressed on
// the box then resists twisting with all its corners). Friction and joint limits stay hard:
// regularised friction lets a resting box creep.
const IMPEDANCE: f32 = 0.9;
// Share of a limit violation or a contact's depth removed per substep: stable, no bounce.
const RECOVERY: f32 = 0.2;

// Inertia (world frame) times x, and its inverse times x, for orientation r.
fn inertia_mul(r: vec4<f32>, inertia: vec3<f32>, x: vec3<f32>) -> vec3<f32> {
    return quat_rotate(r, inertia * quat_rotate(quat_conj(r), x));
}

fn inertia_solve(r: vec4<f32>, inertia: vec3<f32>, x: vec3<f32>) -> vec3<f32> {
    return quat_rotate(r, quat_rotate(quat_conj(r), x) / inertia);
}

// Whether dof i, at position q, leaves its range this substep at velocity v.
fn leaves_range(i: u32, q: f32, v: f32, h: f32) -> bool {
    let rg = dofs[i].range;
    let qn = q + h * v;
    return rg.x <= rg.y && (qn < rg.x || qn > rg.y);
}

// Dof i's limit row, leaving its range: x its sign (+1: the lower limit), y its right-hand side.
fn limit_row(i: u32, q: f32, v: f32, h: f32) -> vec2<f32> {
    let rg = dofs[i].range;
    let lower = q + h * v < rg.x;
    let s = select(-1.0, 1.0, lower);
    let e = s * (select(rg.y, rg.x, lower) - q); // > 0: already past the limit
    return vec2<f32>(s, e / h * select(1.0, RECOVERY, e > 0.0));
}

// A contact's first tangent, for its normal n (the second is cross(n, t1)).
fn tangent(n: vec3<f32>) -> vec3<f32> {
    return normalize(select(cross(n, vec3<f32>(1.0, 0.0, 0.0)), cross(n, vec3<f32>(0.0, 1.0, 0.0)), abs(n.x) > 0.5));
}

// The regularisation of a contact normal whose J M^-1 J^T is a.
fn softness(a: f32) -> f32 {
    return a * (1.0 - IMPEDANCE) / IMPEDANCE;
}

// The impulses (normal, tangents) the last solve left on the contact with this key; 0 for a new one.
fn last_impulse(env: u32, c: u32, key: u32) -> vec3<f32> {
    // Most contacts keep their slot; the others are searched (used slots come first).
    var w = impulse[env * MAX_CON + c];
    for (var s = 0u; w.key != key && s < MAX_CON; s++) {
        w = impulse[env * MAX_CON + s];
        if w.key == NO_KEY {
            break;
        }
    }
    return select(vec3<f32>(0.0), vec3<f32>(w.n, w.t1, w.t2), w.key == key);
}

// The friction pair's new impulses, Gauss-Seidel on each then projected on the cone of radius limit.
fn friction_step(lambda: vec2<f32>, jv: vec2<f32>, a: vec2<f32>, limit: f32) -> vec2<f32> {
    var l = lambda - jv / a;
    let len = length(l);
    if len > limit {
        l *= limit / len;
    }
    return l;
}

// The free box's step at velocity v, w0: semi-implicit, and the new orientation's inertia carries
// the same angular momentum.
fn step_box(env: u32, b: FreeBox, c: vec3<f32>, q: vec4<f32>, v: vec3<f32>, w0: vec3<f32>, h: f32) {
    let momentum = inertia_mul(q, b.inertia, w0);
    let p = c + h * v;
    let r = quat_normalize(q + 0.5 * h * quat_mul(vec4<f32>(0.0, w0), q));
    let w = inertia_solve(r, b.inertia, momentum);
    for (var i = 0u; i < 3u; i++) {
        box_pose[env * 7u + i] = p[i];
        box_vel[env * 6u + i] = v[i];
        box_vel[env * 6u + 3u + i] = w[i];
    }
    for (var i = 0u; i < 4u; i++) {
        box_pose[env * 7u + 3u + i] = r[i];
    }
}
