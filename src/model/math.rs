//! f64 rotations for loading models (URDF rpy, inertia frames); the f32 twins of the shader math live
//! in src/cpu/math.rs.

/// URDF rpy (fixed axes X, then Y, then Z) as a quaternion (w, x, y, z): q = qz(yaw) qy(pitch) qx(roll).
pub fn quat_from_rpy([r, p, y]: [f64; 3]) -> [f64; 4] {
    let (sr, cr) = (0.5 * r).sin_cos();
    let (sp, cp) = (0.5 * p).sin_cos();
    let (sy, cy) = (0.5 * y).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// Rotation matrix (row-major) of a unit quaternion (w, x, y, z).
pub fn mat_from_quat([w, x, y, z]: [f64; 4]) -> [[f64; 3]; 3] {
    [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ]
}

/// R I R^T for an inertia given as ixx, iyy, izz, ixy, ixz, iyz; same packing out.
pub fn rotate_inertia(r: [[f64; 3]; 3], [ixx, iyy, izz, ixy, ixz, iyz]: [f64; 6]) -> [f64; 6] {
    let i = [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]];
    let mut o = [[0.0; 3]; 3];
    for a in 0..3 {
        for b in 0..3 {
            o[a][b] = (0..3).map(|k| (0..3).map(|l| r[a][k] * i[k][l] * r[b][l]).sum::<f64>()).sum();
        }
    }
    [o[0][0], o[1][1], o[2][2], o[0][1], o[0][2], o[1][2]]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn rpy_matches_axis_rotations() {
        // roll -pi/2 is MuJoCo's quat "1 -1 0 0" (normalised)
        let q = quat_from_rpy([-FRAC_PI_2, 0.0, 0.0]);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        for (a, b) in q.iter().zip([h, -h, 0.0, 0.0]) {
            assert!((a - b).abs() < 1e-12, "{q:?}");
        }
        // yaw then pitch: R = Rz Ry, so the x axis goes to Rz(Ry x)
        let m = mat_from_quat(quat_from_rpy([0.0, FRAC_PI_2, FRAC_PI_2]));
        let x = [m[0][0], m[1][0], m[2][0]];
        for (a, b) in x.iter().zip([0.0, 0.0, -1.0]) {
            assert!((a - b).abs() < 1e-12, "{x:?}");
        }
    }

    #[test]
    fn inertia_rotation_about_z_swaps_axes() {
        let m = mat_from_quat(quat_from_rpy([0.0, 0.0, FRAC_PI_2]));
        let i = rotate_inertia(m, [1.0, 2.0, 3.0, 0.0, 0.0, 0.0]);
        for (a, b) in i.iter().zip([2.0, 1.0, 3.0, 0.0, 0.0, 0.0]) {
            assert!((a - b).abs() < 1e-12, "{i:?}");
        }
    }
}
