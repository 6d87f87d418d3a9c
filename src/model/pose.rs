//! Quaternions as this project stores them (configs, GPU buffers, files): (w, x, y, z) arrays, to and
//! from glam's (x, y, z, w) types for host-side math.

use glam::Quat;

pub fn quat([w, x, y, z]: [f32; 4]) -> Quat {
    Quat::from_xyzw(x, y, z, w)
}

pub fn wxyz(q: Quat) -> [f32; 4] {
    [q.w, q.x, q.y, q.z]
}
