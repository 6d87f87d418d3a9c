//! The `#[repr(C)]` mirrors of the WGSL structs, one file per shader family, with their constants:
//! the types the host writes into GPU buffers and the twins read. Each file's tests check every
//! field's offset against naga's layout of the struct (build.rs extracts them from the shaders).
//! This module imports nothing of the crate, so every other module can use it without a cycle.

pub mod model;
pub mod present;
pub mod render;
pub mod task;
