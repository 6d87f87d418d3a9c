// Small dense symmetric positive definite systems in registers (up to MAX_DOF), row-major n x n,
// solved with a Cholesky factor made elsewhere (solve.wgsl: dynamics.wgsl's qld).
// CPU twin: src/cpu/linalg.rs.

//!include shared/model.wgsl

var<private> lin_a: array<f32, 256>;     // MAX_DOF * MAX_DOF: a Cholesky factor L, lower triangle
var<private> lin_x: array<f32, MAX_DOF>; // right-hand side, then the solution

// lin_x <- (L L^T)^-1 lin_x, with L in lin_a.
fn chol_solve(n: u32) {
    for (var i = 0u; i < n; i++) {
        var s = lin_x[i];
        for (var k = 0u; k < i; k++) {
            s -= lin_a[i * n + k] * lin_x[k];
        }
        lin_x[i] = s / lin_a[i * n + i];
    }
    for (var ii = 0u; ii < n; ii++) {
        let i = n - 1u - ii;
        var s = lin_x[i];
        for (var k = i + 1u; k < n; k++) {
            s -= lin_a[k * n + i] * lin_x[k];
        }
        lin_x[i] = s / lin_a[i * n + i];
    }
}
