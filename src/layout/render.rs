//! `#[repr(C)]` mirrors of the WGSL structs in shaders/shared/render.wgsl; `tests::layouts_match_wgsl`
//! checks every field's offset.

use bytemuck::{Pod, Zeroable};

/// Mirrors WGSL `NEAR` (m).
pub const NEAR: f32 = 0.01;
/// Mirrors the raster shader's tile side (pixels).
pub const TILE: u32 = 64;
/// Mirrors WGSL `MAX_TRI`: triangles per environment.
pub const MAX_TRI: usize = 2048;
/// Mirrors WGSL `MASK_WORDS`: the raster's body mask holds 32 MASK_WORDS bodies (the box included).
pub const MASK_WORDS: usize = 4;
/// Workgroup memory of the raster shader (bytes): visibility keys of a tile, triangle colours,
/// bounds, the body mask and its union.
pub const WORKGROUP_BYTES: u32 = 4 * (TILE * TILE) + 4 * MAX_TRI as u32 + 8 + 4 * MASK_WORDS as u32 + 4;
/// Mirror WGSL `TRI_BITS`, `TRI_MASK`, `DEPTH_MAX`, `DEPTH_SCALE`: the visibility key.
pub const TRI_BITS: u32 = 12;
pub const TRI_MASK: u32 = 4095;
pub const DEPTH_MAX: f32 = 1048575.0;
pub const DEPTH_SCALE: f32 = 10485.75;

/// Mirrors WGSL `Tri`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Tri {
    pub a: [f32; 3],
    pub body: u32,
    pub b: [f32; 3],
    pub pad0: u32,
    pub c: [f32; 3],
    pub pad1: u32,
    pub rgb: [f32; 3],
    pub pad2: u32,
}

/// Mirrors WGSL `Camera`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Camera {
    pub pos: [f32; 3],
    pub fx: f32,
    pub right: [f32; 3],
    pub fy: f32,
    pub up: [f32; 3],
    pub cx: f32,
    pub fwd: [f32; 3],
    pub cy: f32,
}

/// Mirrors WGSL `RasterOpt`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct RasterOpt {
    pub light: [f32; 3],
    pub ambient: f32,
    pub ground_a: [f32; 3],
    pub checker: f32,
    pub ground_b: [f32; 3],
    pub far: f32,
    pub background: [f32; 3],
    pub spacing: f32,
    pub n_env: u32,
    pub n_body: u32,
    pub n_tri: u32,
    pub n_cam: u32,
    pub width: u32,
    pub height: u32,
    pub tiles_x: u32,
    pub tiles_y: u32,
    pub env_per_view: u32,
    pub grid_cols: u32,
    pub grid_rows: u32,
    pub view0: u32,
    pub n_view: u32,
    pub pad0: u32,
    pub pad1: u32,
    pub pad2: u32,
}

#[cfg(test)]
mod tests {
    #[test]
    fn layouts_match_wgsl() {
        assert_wgsl_layout!(super::Tri, "Tri", [a, body, b, pad0, c, pad1, rgb, pad2]);
        assert_wgsl_layout!(super::Camera, "Camera", [pos, fx, right, fy, up, cx, fwd, cy]);
        assert_wgsl_layout!(
            super::RasterOpt,
            "RasterOpt",
            [
                light,
                ambient,
                ground_a,
                checker,
                ground_b,
                far,
                background,
                spacing,
                n_env,
                n_body,
                n_tri,
                n_cam,
                width,
                height,
                tiles_x,
                tiles_y,
                env_per_view,
                grid_cols,
                grid_rows,
                view0,
                n_view,
                pad0,
                pad1,
                pad2
            ]
        );
    }
}
