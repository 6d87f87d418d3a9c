//! `#[repr(C)]` mirrors of the WGSL structs in shaders/shared/task.wgsl (checked by
//! `tests::layouts_match_wgsl`).

use bytemuck::{Pod, Zeroable};

pub const MODE_STEP: u32 = 0;
pub const MODE_RESET: u32 = 1;
pub const MODE_RESET_SPREAD: u32 = 2;
pub const N_OBS: usize = 14;
pub const DRAWS_PER_RESET: u32 = 4;

/// Mirrors WGSL `TaskOpt`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct TaskOpt {
    pub box_lo: [f32; 4],
    pub box_hi: [f32; 4],
    pub seed: u32,
    pub max_len: u32,
    pub mode: u32,
    pub left: u32,
    pub right: u32,
    pub dt: f32,
    pub reward_scale: f32,
    pub keypoint: f32,
    pub tip_offset: f32,
    pub knock_m: f32,
    pub knock_cos: f32,
    pub pad0: u32,
}

/// Mirrors WGSL `Episode`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Pod, Zeroable)]
pub struct Episode {
    pub len: u32,
    pub resets: u32,
    pub sum: f32,
    pub pad0: u32,
}

#[cfg(test)]
mod tests {
    #[test]
    fn layouts_match_wgsl() {
        assert_wgsl_layout!(
            super::TaskOpt,
            "TaskOpt",
            [box_lo, box_hi, seed, max_len, mode, left, right, dt, reward_scale, keypoint, tip_offset, knock_m, knock_cos, pad0]
        );
        assert_wgsl_layout!(super::Episode, "Episode", [len, resets, sum, pad0]);
    }
}
