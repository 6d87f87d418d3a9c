//! Plain-Rust twins of the shader stages: same inputs, same outputs, same f32 arithmetic, one thread.
//! They are the reference the GPU kernels are tested against, and the baseline of the benchmarks.

pub mod collide;
pub mod dynamics;
pub mod grasp_task;
pub mod ik;
pub mod jacobian;
pub mod kinematics;
pub mod linalg;
pub mod math;
pub mod physics;
pub mod raster;
pub mod rng;
pub mod solve;
pub mod tree;
