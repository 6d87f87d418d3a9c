//! grasp-gpu: a GPU engine that teaches a Franka Panda to grasp. WGSL compute shaders step thousands of
//! environments; Burn, on the same wgpu device, trains the networks from those buffers in place.
//!
//! Layering (imports run one way): cli -> task -> render -> sim -> model -> gpu/config, and rl beside them
//! (task implements rl's environment trait); cpu holds the shaders' twins.

/// Asserts that a `#[repr(C)]` struct has the size and field offsets naga computes for the WGSL
/// struct of that name (build.rs extracts them from shaders/shared/).
#[cfg(test)]
macro_rules! assert_wgsl_layout {
    ($ty:ty, $name:literal, [$($f:ident),*]) => {{
        let (_, size, fields) = crate::wgsl_layouts::WGSL_LAYOUTS
            .iter()
            .find(|(n, ..)| *n == $name)
            .unwrap_or_else(|| panic!("no WGSL struct {}", $name));
        assert_eq!(std::mem::size_of::<$ty>() as u32, *size, "size of {}", $name);
        let rust: &[(&str, u32)] = &[$((stringify!($f), std::mem::offset_of!($ty, $f) as u32)),*];
        assert_eq!(rust, *fields, "fields of {}", $name);
    }};
}

#[cfg(test)]
mod wgsl_layouts {
    include!(concat!(env!("OUT_DIR"), "/wgsl_layouts.rs"));
}

pub mod cli;
pub mod config;
pub mod cpu;
pub mod gpu;
pub mod host;
pub mod model;
pub mod render;
pub mod rl;
pub mod sim;
pub mod task;
pub mod viewer;
