//! Plain-Rust twins of the shader stages: same inputs, same outputs, same f32 arithmetic, one thread.
//! They are the reference the GPU kernels are tested against, and the baseline of the benchmarks.
//! Their vector and quaternion math is their own (math.rs, linalg.rs), not glam's as on the rest of
//! the host: a twin must repeat its shader's formulas in the shader's order of operations to round
//! as the shader does, which glam's formulas and SIMD paths do not promise.

pub mod collide;
pub mod dynamics;
pub mod grasp_task;
pub mod ik;
pub mod jacobian;
pub mod kinematics;
pub mod linalg;
pub mod math;
pub mod physics;
pub mod present;
pub mod raster;
pub mod rng;
pub mod solve;
pub mod tree;
