// Small dense symmetric positive definite systems in registers (up to MAX_DOF), row-major n x n.
// CPU twin: src/cpu/linalg.rs.

//!include shared/model.wgsl

var<private> lin_a: array<f32, 256>;     // MAX_DOF * MAX_DOF: the matrix, then its Cholesky factor
var<private> lin_x: array<f32, MAX_DOF>; // right-hand side, then the solution

// In place: the lower triangle of `lin_a` becomes L with L L^T = lin_a.
fn chol_factor(n: u32) {
    for (var j = 0u; j < n; j++) {
        var d = lin_a[j * n + j];
        for (var k = 0u; k < j; k++) {
            d -= lin_a[j * n + k] * lin_a[j * n + k];
        }
        let l = sqrt(max(d, 1e-20));
        lin_a[j * n + j] = l;
        for (var i = j + 1u; i < n; i++) {
            var s = lin_a[i * n + j];
            for (var k = 0u; k < j; k++) {
                s -= lin_a[i * n + k] * lin_a[j * n + k];
            }
            lin_a[i * n + j] = s / l;
        }
    }
}

// lin_x <- (L L^T)^-1 lin_x, with L from chol_factor.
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
