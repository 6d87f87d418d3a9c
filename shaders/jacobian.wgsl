// World-frame Jacobian of one body's origin (dims.body) with respect to all dofs, linear rows first:
// J[0..3] = d(xpos)/dq, J[3..6] = angular velocity / dq. One thread per environment.
// CPU twin: src/twin/jacobian.rs. Dispatcher: src/sim/jacobian.rs.
//
// | binding | name   | shape               | meaning                        | unit      |
// |---------|--------|---------------------|--------------------------------|-----------|
// | 0       | dims   | Dims                | n_env, n_body, nv, body        |           |
// | 1       | bodies | (n_body) Body       | the model                      |           |
// | 2       | xpos   | (n_env, n_body, 3)  | body origins, world (in)       | m         |
// | 3       | xquat  | (n_env, n_body, 4)  | body orientations, world (in)  | wxyz      |
// | 4       | jac    | (n_env, 6, nv)      | Jacobian of the body (out)     | m/rad, 1  |

//!include shared/tree.wgsl

@group(0) @binding(2) var<storage, read_write> xpos: array<f32>;
@group(0) @binding(3) var<storage, read_write> xquat: array<f32>;
@group(0) @binding(4) var<storage, read_write> jac: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let env = gid.x;
    if env >= dims.n_env || dims.body >= n_body() {
        return;
    }
    for (var b = 0u; b < n_body(); b++) {
        let o3 = (env * dims.n_body + b) * 3u;
        let o4 = (env * dims.n_body + b) * 4u;
        xp[b] = vec3<f32>(xpos[o3], xpos[o3 + 1u], xpos[o3 + 2u]);
        xr[b] = vec4<f32>(xquat[o4], xquat[o4 + 1u], xquat[o4 + 2u], xquat[o4 + 3u]);
    }
    tree_jacobian(dims.body, xp[dims.body]);
    let nv = dims.nv;
    let base = env * 6u * nv;
    for (var d = 0u; d < n_dof(); d++) {
        for (var k = 0u; k < 3u; k++) {
            jac[base + k * nv + d] = jlin[d][k];
            jac[base + (3u + k) * nv + d] = jang[d][k];
        }
    }
}
