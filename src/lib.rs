//! grasp-gpu: a GPU engine that teaches a Franka Panda to grasp. WGSL compute shaders step thousands of
//! environments; Burn, on the same wgpu device, trains the networks from those buffers in place.
//!
//! Layering (imports run one way; tests/layering.rs fails on a cycle):
//!
//! ```text
//! cli -> eval -> viewer -> task -> render -> sim -> model -> config -> layout
//! cli -> trace -> sim          (the trace format, for comparisons with other simulators)
//! eval, task -> rl -> ops      (task implements rl's environment traits; rl -> config, host)
//! task -> twin -> model        (the shaders' plain-Rust twins; the script uses their math)
//! ```
//!
//! gpu (the device, kernels, buffers) sits under sim, render, task and viewer; layout, the Rust
//! mirrors of every WGSL struct, and ops, the networks' kernels, import nothing of the crate.

// `!(x > 0.0)` is how the checks refuse NaN along with the values out of range.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// The twins and the written-out stages index several arrays by one body, dof or contact, as the
// WGSL they mirror does.
#![allow(clippy::needless_range_loop)]
// Burn's `slice` takes an array of ranges, one per dimension: one range is a 1-d slice.
#![allow(clippy::single_range_in_vec_init)]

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
#[allow(clippy::type_complexity)] // build.rs's table: (struct, size, [(member, offset)])
mod wgsl_layouts {
    include!(concat!(env!("OUT_DIR"), "/wgsl_layouts.rs"));
}

pub mod cli;
pub mod config;
pub mod eval;
pub mod export;
pub mod gpu;
pub mod host;
pub mod layout;
pub mod model;
pub mod ops;
pub mod render;
pub mod rl;
pub mod sim;
pub mod task;
pub mod trace;
pub mod twin;
pub mod viewer;
