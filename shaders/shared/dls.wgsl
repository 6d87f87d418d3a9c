// Damped least squares on the hand Jacobian in jlin/jang: dq = J^T (J J^T + lambda^2 I)^-1 dx.
// CPU twin: src/cpu/ik.rs (dls).

//!include shared/tree.wgsl
//!include shared/linalg.wgsl

var<private> dq: array<f32, MAX_DOF>;

// Row a (0..3 linear, 3..6 angular), column i of the Jacobian.
fn jrow(a: u32, i: u32) -> f32 {
    return select(jang[i][a - 3u], jlin[i][min(a, 2u)], a < 3u);
}

fn dls(dx: array<f32, 6>, lambda: f32) {
    let nv = n_dof();
    for (var a = 0u; a < 6u; a++) {
        for (var b = 0u; b < 6u; b++) {
            var s = select(0.0, lambda * lambda, a == b);
            for (var i = 0u; i < nv; i++) {
                s += jrow(a, i) * jrow(b, i);
            }
            lin_a[a * 6u + b] = s;
        }
        lin_x[a] = dx[a];
    }
    chol_factor(6u);
    chol_solve(6u);
    for (var i = 0u; i < nv; i++) {
        var s = 0.0;
        for (var a = 0u; a < 6u; a++) {
            s += jrow(a, i) * lin_x[a];
        }
        dq[i] = s;
    }
}
