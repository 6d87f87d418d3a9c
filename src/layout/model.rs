//! `#[repr(C)]` mirrors of the WGSL structs in shaders/shared/model.wgsl. Field order, types and
//! padding must match naga's layout; `tests::layouts_match_wgsl` checks every field's offset.

use bytemuck::{Pod, Zeroable};

pub const JNT_FIXED: u32 = 0;
pub const JNT_HINGE: u32 = 1;
pub const JNT_SLIDE: u32 = 2;
/// Mirrors WGSL `MAX_BODY`: the per-thread scratch size of the kernels.
pub const MAX_BODY: usize = 16;
/// Mirrors WGSL `MAX_DOF`.
pub const MAX_DOF: usize = 16;

/// Mirrors WGSL `Body`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Body {
    pub pos: [f32; 4],
    pub quat: [f32; 4],
    pub axis: [f32; 4],
    pub com_mass: [f32; 4],
    pub inertia: [f32; 4],
    pub inertia_off: [f32; 4],
    pub parent: i32,
    pub jnt_type: u32,
    pub qpos_adr: u32,
    pub dof_adr: u32,
}

/// Mirrors WGSL `Dims`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Dims {
    pub n_env: u32,
    pub n_body: u32,
    pub nq: u32,
    pub nv: u32,
    pub body: u32,
    pub pad0: u32,
    pub pad1: u32,
    pub pad2: u32,
}

/// Geometry kinds of WGSL `Geom.kind`.
pub const GEOM_BOX: u32 = 0;
pub const GEOM_CAPSULE: u32 = 1;
pub const GEOM_CYLINDER: u32 = 2;
pub const GEOM_SPHERE: u32 = 3;
/// Bits of WGSL `Geom.flags`.
pub const GEOM_COLLIDE: u32 = 1;
pub const GEOM_VISUAL: u32 = 2;

/// Mirrors WGSL `Dof`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Dof {
    pub range: [f32; 2],
    pub armature: f32,
    pub damping: f32,
    pub kp: f32,
    pub kv: f32,
    pub force_limit: f32,
    pub pad0: f32,
}

/// Mirrors WGSL `Opt`: physics options of one launch.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Opt {
    pub gravity: [f32; 3],
    pub timestep: f32,
    pub friction: f32,
    pub pad0: f32,
    pub pad1: f32,
    pub pad2: f32,
}

/// Mirrors WGSL `IkOpt`: the options of both IK stages.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct IkOpt {
    pub damping: f32,
    pub action_scale: f32,
    pub gripper: f32,
    pub max_iter: u32,
    pub pos_tol: f32,
    pub rot_tol: f32,
    pub finger0: u32,
    pub finger1: u32,
    pub ranges: u32,
}

/// Mirrors WGSL `Geom`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Geom {
    pub pos: [f32; 4],
    pub quat: [f32; 4],
    pub size: [f32; 4],
    pub rgba: [f32; 4],
    pub body: u32,
    pub kind: u32,
    pub flags: u32,
    pub pad0: u32,
}

/// Mirrors WGSL `MAX_CON`: contacts kept per environment.
pub const MAX_CON: usize = 16;
/// Mirrors WGSL `CON_GROUND`, `CON_BOX`: the non-arm sides of a contact.
pub const CON_GROUND: i32 = -1;
pub const CON_BOX: i32 = -2;

/// Mirrors WGSL `Contact`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Contact {
    pub pos: [f32; 4],
    pub normal: [f32; 4],
    pub body_a: i32,
    pub body_b: i32,
    pub key: u32,
    pub pad0: u32,
}

/// Mirrors WGSL `contact_key`: the box's corner k against the ground is k, geom g's feature f is
/// 8 + 24 g + f (a box geom: its corners against the box 0..8, the box's corners against it 8..16, its
/// corners against the ground 16..24; a capsule: its spheres against the box 0..3, against the ground
/// 16..18).
pub fn contact_key(g: usize, f: usize) -> u32 {
    (8 + 24 * g + f) as u32
}

/// Mirrors WGSL `NO_KEY`, `Impulse`: a contact's impulse from the last solve, by its key.
pub const NO_KEY: u32 = u32::MAX;
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Impulse {
    pub key: u32,
    pub n: f32,
    pub t1: f32,
    pub t2: f32,
}

impl Impulse {
    pub const NONE: Impulse = Impulse { key: NO_KEY, n: 0.0, t1: 0.0, t2: 0.0 };
}

/// Mirrors WGSL `FreeBox`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct FreeBox {
    pub half: [f32; 3],
    pub mass: f32,
    pub inertia: [f32; 3],
    pub friction: f32,
    pub free: u32,
    pub pad0: u32,
    pub pad1: u32,
    pub pad2: u32,
}

impl FreeBox {
    /// A solid box of full extents `size` (m) and `mass` (kg).
    pub fn solid(size: [f32; 3], mass: f32, friction: f32, free: bool) -> Self {
        let [x, y, z] = size.map(|s| s * s);
        let inertia = [y + z, x + z, x + y].map(|s| mass * s / 12.0);
        Self { half: size.map(|s| 0.5 * s), mass, inertia, friction, free: free as u32, pad0: 0, pad1: 0, pad2: 0 }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn layouts_match_wgsl() {
        assert_wgsl_layout!(super::Body, "Body", [pos, quat, axis, com_mass, inertia, inertia_off, parent, jnt_type, qpos_adr, dof_adr]);
        assert_wgsl_layout!(super::Dof, "Dof", [range, armature, damping, kp, kv, force_limit, pad0]);
        assert_wgsl_layout!(super::Opt, "Opt", [gravity, timestep, friction, pad0, pad1, pad2]);
        assert_wgsl_layout!(super::Contact, "Contact", [pos, normal, body_a, body_b, key, pad0]);
        assert_wgsl_layout!(super::Impulse, "Impulse", [key, n, t1, t2]);
        assert_wgsl_layout!(super::IkOpt, "IkOpt", [damping, action_scale, gripper, max_iter, pos_tol, rot_tol, finger0, finger1, ranges]);
        assert_wgsl_layout!(super::Geom, "Geom", [pos, quat, size, rgba, body, kind, flags, pad0]);
        assert_wgsl_layout!(super::Dims, "Dims", [n_env, n_body, nq, nv, body, pad0, pad1, pad2]);
        assert_wgsl_layout!(super::FreeBox, "FreeBox", [half, mass, inertia, friction, free, pad0, pad1, pad2]);
    }
}
