//! The viewer's frame: the dispatcher of shaders/present.wgsl (twin: src/twin/present.rs). It lays
//! rendered views out in the window's pixels, in the surface's byte order, ready for a
//! buffer-to-texture copy.
//!
//! | buffer | shape                   | meaning                                        |
//! |--------|-------------------------|------------------------------------------------|
//! | opt    | PresentOpt              | the layout                                     |
//! | pixels | (out_height, row) u32   | 8-bit pixels of the window, rows 256-byte aligned |

use crate::gpu::{Gpu, WORKGROUP};
use crate::layout::present::PresentOpt;
use cubecl::server::Handle;

/// One window size's layout and its pixels on the GPU.
pub struct Frame {
    pub opt: PresentOpt,
    opt_buf: Handle,
    pub pixels: Handle,
}

impl Frame {
    pub fn new(gpu: &Gpu, opt: PresentOpt) -> Self {
        Self { opt, opt_buf: gpu.upload(&[opt]), pixels: gpu.upload(&vec![0u32; (opt.row * opt.out_height) as usize]) }
    }

    /// Fills `pixels` from `image` (n_view, 3 n_cam, height, width).
    pub fn draw(&self, gpu: &Gpu, image: &Handle) {
        let o = &self.opt;
        assert_eq!(image.size_in_used(), 4 * (o.n_view * 3 * o.n_cam * o.width * o.height) as u64, "image does not match the layout");
        let groups = (o.row * o.out_height).div_ceil(WORKGROUP).min(gpu.limits.max_compute_workgroups_per_dimension);
        gpu.launch_groups("present", groups, &[&self.opt_buf, image, &self.pixels]);
    }
}
