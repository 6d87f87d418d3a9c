// World-frame Jacobian of one body's origin (dims.body) with respect to all dofs, linear rows first:
// J[0..3] = d(xpos)/dq, J[3..6] = angular velocity / dq. One thread per environment.
// CPU twin: src/cpu/jacobian.rs. Dispatcher: src/sim/jacobian.rs.
//
// | binding | name   | shape               | meaning                        | unit      |
// |---------|--------|---------------------|--------------------------------|-----------|
// | 0       | dims   | Dims                | n_env, n_body, nv, body        |           |
// | 1       | bodies | (n_body) Body       | the model                      |           |
// | 2       | xpos   | (n_env, n_body, 3)  | body origins, world (in)       | m         |
// | 3       | xquat  | (n_env, n_body, 4)  | body orientations, world (in)  | wxyz      |
// | 4       | jac    | (n_env, 6, nv)      | Jacobian of the body (out)     | m/rad, 1  |

//!include shared/quat.wgsl
//!include shared/model.wgsl

@group(0) @binding(0) var<storage, read_write> dims: Dims;
@group(0) @binding(1) var<storage, read_write> bodies: array<Body>;
@group(0) @binding(2) var<storage, read_write> xpos: array<f32>;
@group(0) @binding(3) var<storage, read_write> xquat: array<f32>;
@group(0) @binding(4) var<storage, read_write> jac: array<f32>;

fn body_pos(env: u32, b: u32) -> vec3<f32> {
    let o = (env * dims.n_body + b) * 3u;
    return vec3<f32>(xpos[o], xpos[o + 1u], xpos[o + 2u]);
}

fn body_quat(env: u32, b: u32) -> vec4<f32> {
    let o = (env * dims.n_body + b) * 4u;
    return vec4<f32>(xquat[o], xquat[o + 1u], xquat[o + 2u], xquat[o + 3u]);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let env = gid.x;
    if env >= dims.n_env || dims.body >= dims.n_body {
        return;
    }
    let nv = dims.nv;
    let base = env * 6u * nv;
    for (var i = 0u; i < 6u * nv; i++) {
        jac[base + i] = 0.0;
    }
    let target_pos = body_pos(env, dims.body);
    // Walk from the body to the root: only its ancestors' joints move it.
    var b = i32(dims.body);
    for (var guard = 0u; b >= 0 && guard < MAX_BODY; guard++) {
        let body = bodies[b];
        let d = body.dof_adr;
        if body.jnt_type != JNT_FIXED && d < nv {
            let axis = quat_rotate(body_quat(env, u32(b)), body.axis.xyz);
            var lin = axis;
            var ang = vec3<f32>(0.0);
            if body.jnt_type == JNT_HINGE {
                // the joint's anchor is the body origin
                lin = cross(axis, target_pos - body_pos(env, u32(b)));
                ang = axis;
            }
            jac[base + 0u * nv + d] = lin.x;
            jac[base + 1u * nv + d] = lin.y;
            jac[base + 2u * nv + d] = lin.z;
            jac[base + 3u * nv + d] = ang.x;
            jac[base + 4u * nv + d] = ang.y;
            jac[base + 5u * nv + d] = ang.z;
        }
        b = body.parent;
    }
}
