//! Twin of the Cholesky factorisation and solve the generated stages write out (src/sim/tree.rs,
//! cholesky and chol_solve): a small SPD matrix, row-major n x n, factored in place.

/// The lower triangle of `a` becomes L with L L^T = a.
pub fn chol_factor(a: &mut [f32], n: usize) {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        let l = d.max(1e-20).sqrt();
        a[j * n + j] = l;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / l;
        }
    }
}

/// x <- (L L^T)^-1 x.
pub fn chol_solve(l: &[f32], n: usize, x: &mut [f32]) {
    for i in 0..n {
        let mut s = x[i];
        for k in 0..i {
            s -= l[i * n + k] * x[k];
        }
        x[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = x[i];
        for k in i + 1..n {
            s -= l[k * n + i] * x[k];
        }
        x[i] = s / l[i * n + i];
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn solves_a_spd_system() {
        let a = [4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0];
        let mut l = a;
        super::chol_factor(&mut l, 3);
        let mut x = [1.0, -2.0, 0.5];
        super::chol_solve(&l, 3, &mut x);
        for i in 0..3 {
            let ax: f32 = (0..3).map(|k| a[i * 3 + k] * x[k]).sum();
            assert!((ax - [1.0, -2.0, 0.5][i]).abs() < 1e-5, "{x:?}");
        }
    }
}
