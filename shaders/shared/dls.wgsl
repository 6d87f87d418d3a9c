// Damped least squares on the hand Jacobian in jlin/jang: dq = J^T (J J^T + lambda^2 I)^-1 dx.
// CPU twin: src/cpu/ik.rs (dls). The IK kernels that include it bind, after tree.wgsl's dims (0) and
// bodies (1), their options at 2 and the joint positions they start from at 3.

//!include shared/tree.wgsl
//!include shared/linalg.wgsl

@group(0) @binding(2) var<storage, read_write> opt: IkOpt;
@group(0) @binding(3) var<storage, read_write> qpos: array<f32>;

var<private> dq: array<f32, MAX_DOF>;

fn outer(a: vec3<f32>, b: vec3<f32>) -> mat3x3<f32> {
    return mat3x3<f32>(a * b.x, a * b.y, a * b.z);
}

fn dls(dx: array<f32, 6>, lambda: f32) {
    let nv = n_dof();
    // J J^T in 3x3 blocks: [[ll, la], [la^T, aa]]
    var ll = mat3x3<f32>();
    var la = mat3x3<f32>();
    var aa = mat3x3<f32>();
    for (var i = 0u; i < nv; i++) {
        ll += outer(jlin[i], jlin[i]);
        la += outer(jlin[i], jang[i]);
        aa += outer(jang[i], jang[i]);
    }
    let l2 = lambda * lambda;
    for (var r = 0u; r < 3u; r++) {
        for (var c = 0u; c < 3u; c++) {
            let d = select(0.0, l2, r == c);
            lin_a[r * 6u + c] = ll[c][r] + d;
            lin_a[r * 6u + c + 3u] = la[c][r];
            lin_a[(r + 3u) * 6u + c] = la[r][c];
            lin_a[(r + 3u) * 6u + c + 3u] = aa[c][r] + d;
        }
    }
    for (var a = 0u; a < 6u; a++) {
        lin_x[a] = dx[a];
    }
    chol_factor(6u);
    chol_solve(6u);
    let yl = vec3<f32>(lin_x[0], lin_x[1], lin_x[2]);
    let ya = vec3<f32>(lin_x[3], lin_x[4], lin_x[5]);
    for (var i = 0u; i < nv; i++) {
        dq[i] = dot(jlin[i], yl) + dot(jang[i], ya);
    }
}

// An IK kernel's start: false for a thread past the last environment (or a hand the model lacks),
// else true with this environment's joint positions in q.
fn ik_begin(env: u32) -> bool {
    if env >= dims.n_env || dims.body >= n_body() {
        return false;
    }
    for (var i = 0u; i < n_dof(); i++) {
        q[i] = qpos[env * dims.nq + i];
    }
    return true;
}
