// Forward kinematics: world poses of every body from qpos, one thread per environment.
// CPU twin: src/cpu/kinematics.rs. Dispatcher: src/sim/kinematics.rs.
//
// | binding | name   | shape               | meaning                        | unit  |
// |---------|--------|---------------------|--------------------------------|-------|
// | 0       | dims   | Dims                | n_env, n_body, nq              |       |
// | 1       | bodies | (n_body) Body       | the model                      |       |
// | 2       | qpos   | (n_env, nq)         | joint positions (state in)     | rad/m |
// | 3       | xpos   | (n_env, n_body, 3)  | body origins, world (out)      | m     |
// | 4       | xquat  | (n_env, n_body, 4)  | body orientations, world (out) | wxyz  |

//!include shared/quat.wgsl
//!include shared/model.wgsl

@group(0) @binding(0) var<storage, read_write> dims: Dims;
@group(0) @binding(1) var<storage, read_write> bodies: array<Body>;
@group(0) @binding(2) var<storage, read_write> qpos: array<f32>;
@group(0) @binding(3) var<storage, read_write> xpos: array<f32>;
@group(0) @binding(4) var<storage, read_write> xquat: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let env = gid.x;
    if env >= dims.n_env {
        return;
    }
    // Poses kept in registers: a child reads its parent's, never the output buffers.
    var pos: array<vec3<f32>, MAX_BODY>;
    var rot: array<vec4<f32>, MAX_BODY>;
    let n_body = min(dims.n_body, MAX_BODY);
    for (var b = 0u; b < n_body; b++) {
        let body = bodies[b];
        var p = body.pos.xyz;
        var q = body.quat;
        if body.parent >= 0 {
            let pp = pos[body.parent];
            let pq = rot[body.parent];
            p = pp + quat_rotate(pq, p);
            q = quat_mul(pq, q);
        }
        let qj = qpos[env * dims.nq + body.qpos_adr];
        if body.jnt_type == JNT_HINGE {
            q = quat_mul(q, quat_axis_angle(body.axis.xyz, qj));
        } else if body.jnt_type == JNT_SLIDE {
            p = p + quat_rotate(q, body.axis.xyz * qj);
        }
        q = quat_normalize(q);
        pos[b] = p;
        rot[b] = q;
        let o3 = (env * dims.n_body + b) * 3u;
        let o4 = (env * dims.n_body + b) * 4u;
        xpos[o3] = p.x;
        xpos[o3 + 1u] = p.y;
        xpos[o3 + 2u] = p.z;
        xquat[o4] = q.x;
        xquat[o4 + 1u] = q.y;
        xquat[o4 + 2u] = q.z;
        xquat[o4 + 3u] = q.w;
    }
}
