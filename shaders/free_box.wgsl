// One substep of the free box against the ground plane z = 0 (twin: src/cpu/free_box.rs;
// dispatcher: src/sim/free_box.rs). Gravity; the box's 8 corners as contact points (a corner closer
// than MARGIN gets a speculative contact: it may close the gap this substep but not cross it; a
// corner below the plane is pushed out, RECOVERY of its depth per substep); projected Gauss-Seidel
// over the contacts' normal and friction impulses (friction in a circular cone |f_t| <= mu f_n),
// ITERS sweeps, impulses accumulated; then semi-implicit integration that keeps the angular momentum
// of the rotation (so a tumbling box gains no energy). Environments whose box is fixed are left alone.
//
// | binding | name     | shape          | meaning                                        | unit       |
// |---------|----------|----------------|------------------------------------------------|------------|
// | 0       | dims     | Dims           | n_env                                          |            |
// | 1       | opt      | Opt            | gravity, substep                               |            |
// | 2       | boxes    | (n_env) FreeBox| size, mass, inertia, friction, free            |            |
// | 3       | box_pose | (n_env, 7)     | centre + orientation (in, out)                 | m, wxyz    |
// | 4       | box_vel  | (n_env, 6)     | linear, then angular velocity, world (in, out) | m/s, rad/s |

//!include shared/quat.wgsl
//!include shared/model.wgsl

@group(0) @binding(0) var<storage, read_write> dims: Dims;
@group(0) @binding(1) var<storage, read_write> opt: Opt;
@group(0) @binding(2) var<storage, read_write> boxes: array<FreeBox>;
@group(0) @binding(3) var<storage, read_write> box_pose: array<f32>;
@group(0) @binding(4) var<storage, read_write> box_vel: array<f32>;

const ITERS: u32 = 16u;
const MARGIN: f32 = 0.002;
const RECOVERY: f32 = 0.2;

// Inertia (world frame) times x, and its inverse times x, for orientation q.
fn inertia_mul(q: vec4<f32>, inertia: vec3<f32>, x: vec3<f32>) -> vec3<f32> {
    return quat_rotate(q, inertia * quat_rotate(quat_conj(q), x));
}

fn inertia_solve(q: vec4<f32>, inertia: vec3<f32>, x: vec3<f32>) -> vec3<f32> {
    return quat_rotate(q, quat_rotate(quat_conj(q), x) / inertia);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let env = gid.x;
    if env >= dims.n_env {
        return;
    }
    let b = boxes[env];
    if b.free == 0u {
        return;
    }
    let h = opt.timestep;
    let kp = env * 7u;
    let kv = env * 6u;
    var p = vec3<f32>(box_pose[kp], box_pose[kp + 1u], box_pose[kp + 2u]);
    var q = vec4<f32>(box_pose[kp + 3u], box_pose[kp + 4u], box_pose[kp + 5u], box_pose[kp + 6u]);
    var v = vec3<f32>(box_vel[kv], box_vel[kv + 1u], box_vel[kv + 2u]) + h * opt.gravity;
    var w = vec3<f32>(box_vel[kv + 3u], box_vel[kv + 4u], box_vel[kv + 5u]);
    let inv_m = 1.0 / b.mass;

    // Contacts: corner offsets r, the velocity each must reach along +z, and per direction (normal,
    // x, y) the angular response I^-1 (r x d) and the effective inverse mass 1/m + (r x d) . I^-1 (r x d).
    var r: array<vec3<f32>, 8>;
    var target_vn: array<f32, 8>;
    var resp: array<array<vec3<f32>, 3>, 8>;
    var inv_k: array<vec3<f32>, 8>;
    var contacts = 0u;
    for (var k = 0u; k < 8u; k++) {
        let s = vec3<f32>(f32(k & 1u), f32((k >> 1u) & 1u), f32((k >> 2u) & 1u)) * 2.0 - 1.0;
        let rk = quat_rotate(q, b.half * s);
        let z = p.z + rk.z;
        if z < MARGIN {
            contacts |= 1u << k;
            r[k] = rk;
            target_vn[k] = select(-RECOVERY * z / h, -z / h, z >= 0.0);
            let arms = array<vec3<f32>, 3>(vec3<f32>(rk.y, -rk.x, 0.0), vec3<f32>(0.0, rk.z, -rk.y), vec3<f32>(-rk.z, 0.0, rk.x));
            for (var d = 0u; d < 3u; d++) {
                resp[k][d] = inertia_solve(q, b.inertia, arms[d]);
                inv_k[k][d] = inv_m + dot(arms[d], resp[k][d]);
            }
        }
    }

    var lam_n: array<f32, 8>;
    var lam_t: array<vec2<f32>, 8>;
    if contacts != 0u {
        for (var it = 0u; it < ITERS; it++) {
            for (var k = 0u; k < 8u; k++) {
                if ((contacts >> k) & 1u) == 0u {
                    continue;
                }
                let un = v.z + cross(w, r[k]).z;
                let ln = max(lam_n[k] + (target_vn[k] - un) / inv_k[k].x, 0.0);
                let dn = ln - lam_n[k];
                lam_n[k] = ln;
                v.z += dn * inv_m;
                w += resp[k][0] * dn;

                let u = v + cross(w, r[k]);
                var lt = lam_t[k] - vec2<f32>(u.x / inv_k[k].y, u.y / inv_k[k].z);
                let limit = b.friction * lam_n[k];
                let len = length(lt);
                if len > limit {
                    lt *= limit / len;
                }
                let dt = lt - lam_t[k];
                lam_t[k] = lt;
                v += vec3<f32>(dt.x, dt.y, 0.0) * inv_m;
                w += resp[k][1] * dt.x + resp[k][2] * dt.y;
            }
        }
    }

    // Semi-implicit step; the new orientation's inertia carries the same angular momentum.
    let momentum = inertia_mul(q, b.inertia, w);
    p += h * v;
    q = quat_normalize(q + 0.5 * h * quat_mul(vec4<f32>(0.0, w), q));
    w = inertia_solve(q, b.inertia, momentum);
    for (var i = 0u; i < 3u; i++) {
        box_pose[kp + i] = p[i];
        box_vel[kv + i] = v[i];
        box_vel[kv + 3u + i] = w[i];
    }
    for (var i = 0u; i < 4u; i++) {
        box_pose[kp + 3u + i] = q[i];
    }
}
