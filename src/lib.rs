//! grasp-gpu: a GPU engine that teaches a Franka Panda to grasp. WGSL compute shaders step thousands of
//! environments; Burn, on the same wgpu device, trains the networks from those buffers in place.
//!
//! Layering (imports run one way): cli -> sim -> model -> gpu/config; cpu holds the shaders' twins.

pub mod cli;
pub mod config;
pub mod cpu;
pub mod gpu;
pub mod model;
pub mod sim;
