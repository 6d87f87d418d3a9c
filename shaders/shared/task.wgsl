// Layout of the grasp task's buffers. Mirrored by #[repr(C)] structs in src/layout/task.rs; a test checks
// both layouts agree.

const MODE_STEP: u32 = 0u;         // after a physics step: reward, done, reset of done environments
const MODE_RESET: u32 = 1u;        // reset every environment, episode counters at 0
const MODE_RESET_SPREAD: u32 = 2u; // reset every environment, counters at random lengths in [0, max_len)
const N_OBS: u32 = 14u;
const DRAWS_PER_RESET: u32 = 4u;   // x, y, yaw, initial length

struct TaskOpt {
    box_lo: vec4<f32>,   // reset ranges, lower: box x, y, z (m), yaw (rad)
    box_hi: vec4<f32>,   // upper
    seed: u32,
    max_len: u32,        // episode length (control steps)
    mode: u32,           // MODE_*
    left: u32,           // body of the left finger (its orientation is the gripper's; the twin reads
    right: u32,          // these two, the GPU's entry point has them as literals), of the right finger
    dt: f32,             // control step (s): reward = exp(-distance) * reward_scale * dt
    reward_scale: f32,
    keypoint: f32,       // keypoint distance from a frame's origin (m)
    tip_offset: f32,     // gripper frame: finger midpoint lowered by this (m, world z)
    knock_m: f32,        // > 0: the episode ends where the box moved this far (m) in the table's plane
    knock_cos: f32,      // ... or its axes turned out of the vertical by more than acos(knock_cos)
    pad0: u32,
}

struct Episode {
    len: u32,      // steps since the last reset
    resets: u32,   // resets so far: the position of this environment's random stream
    sum: f32,      // reward since the last reset
    pad0: u32,
}
