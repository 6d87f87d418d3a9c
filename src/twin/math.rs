//! Twin of shaders/shared/quat.wgsl: quaternions [w, x, y, z] in f32, the same formulas in the same
//! order (why the twins do not use glam: see the module comment of cpu).

pub type V3 = [f32; 3];
pub type Q = [f32; 4];

pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub fn scale(a: V3, s: f32) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

pub fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// WGSL's length.
pub fn length(a: V3) -> f32 {
    dot(a, a).sqrt()
}

pub fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

pub fn quat_mul(a: Q, b: Q) -> Q {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

pub fn quat_rotate(q: Q, v: V3) -> V3 {
    let u = [q[1], q[2], q[3]];
    let t = scale(cross(u, v), 2.0);
    add(add(v, scale(t, q[0])), cross(u, t))
}

pub fn quat_axis_angle(axis: V3, angle: f32) -> Q {
    let (s, c) = (0.5 * angle).sin_cos();
    [c, axis[0] * s, axis[1] * s, axis[2] * s]
}

pub fn quat_conj(q: Q) -> Q {
    [q[0], -q[1], -q[2], -q[3]]
}

pub fn quat_normalize(q: Q) -> Q {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    q.map(|x| x / n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotate_agrees_with_sandwich_product() {
        let q = quat_normalize([0.3, -0.5, 0.7, 0.2]);
        let v = [0.4, -1.2, 2.0];
        let conj = quat_conj(q);
        let p = quat_mul(quat_mul(q, [0.0, v[0], v[1], v[2]]), conj);
        let r = quat_rotate(q, v);
        for k in 0..3 {
            assert!((p[k + 1] - r[k]).abs() < 1e-5, "{p:?} vs {r:?}");
        }
    }

    #[test]
    fn axis_angle_quarter_turn_about_z_maps_x_to_y() {
        let r = quat_rotate(quat_axis_angle([0.0, 0.0, 1.0], std::f32::consts::FRAC_PI_2), [1.0, 0.0, 0.0]);
        assert!(r[0].abs() < 1e-6 && (r[1] - 1.0).abs() < 1e-6 && r[2].abs() < 1e-6, "{r:?}");
    }
}
