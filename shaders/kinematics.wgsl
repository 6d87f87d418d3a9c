// Forward kinematics: world poses of every body from qpos, one thread per environment.
// CPU twin: src/twin/kinematics.rs. Dispatcher: src/sim/kinematics.rs.
//
// | binding | name   | shape               | meaning                        | unit  |
// |---------|--------|---------------------|--------------------------------|-------|
// | 0       | dims   | Dims                | n_env, n_body, nq              |       |
// | 1       | bodies | (n_body) Body       | the model                      |       |
// | 2       | qpos   | (n_env, nq)         | joint positions (in)           | rad/m |
// | 3       | xpos   | (n_env, n_body, 3)  | body origins, world (out)      | m     |
// | 4       | xquat  | (n_env, n_body, 4)  | body orientations, world (out) | wxyz  |

//!include shared/tree.wgsl

@group(0) @binding(2) var<storage, read_write> qpos: array<f32>;
@group(0) @binding(3) var<storage, read_write> xpos: array<f32>;
@group(0) @binding(4) var<storage, read_write> xquat: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let env = gid.x;
    if env >= dims.n_env {
        return;
    }
    for (var i = 0u; i < min(dims.nq, MAX_DOF); i++) {
        q[i] = qpos[env * dims.nq + i];
    }
    tree_fk();
    for (var b = 0u; b < n_body(); b++) {
        let o3 = (env * dims.n_body + b) * 3u;
        let o4 = (env * dims.n_body + b) * 4u;
        xpos[o3] = xp[b].x;
        xpos[o3 + 1u] = xp[b].y;
        xpos[o3 + 2u] = xp[b].z;
        xquat[o4] = xr[b].x;
        xquat[o4 + 1u] = xr[b].y;
        xquat[o4 + 2u] = xr[b].z;
        xquat[o4 + 3u] = xr[b].w;
    }
}
