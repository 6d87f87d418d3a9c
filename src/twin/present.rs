//! Twin of shaders/present.wgsl: the viewer's frame from rendered views, pixel by pixel.

use crate::layout::present::{PresentOpt, pack};

fn pixel(o: &PresentOpt, image: &[f32], x: u32, y: u32) -> u32 {
    let mx = ((x as f32 + 0.5 - o.x0) / o.scale).floor();
    let my = ((y as f32 + 0.5 - o.y0) / o.scale).floor();
    let view_w = o.n_cam * o.width;
    let rows = o.n_view.div_ceil(o.cols);
    if x >= o.out_width || mx < 0.0 || my < 0.0 || mx >= (o.cols * view_w) as f32 || my >= (rows * o.height) as f32 {
        return o.background;
    }
    let (ux, uy) = (mx as u32, my as u32);
    let view = (uy / o.height) * o.cols + ux / view_w;
    if view >= o.n_view {
        return 0xff00_0000; // an empty grid cell: black
    }
    let cam = (ux % view_w) / o.width;
    let plane = (o.width * o.height) as usize;
    let at = ((view * 3 * o.n_cam + 3 * cam) * o.width * o.height + (uy % o.height) * o.width + ux % o.width) as usize;
    let [r, g, b] = [image[at], image[at + plane], image[at + 2 * plane]];
    pack(if o.bgra == 1 { [b, g, r] } else { [r, g, b] })
}

/// The frame (out_height, row) of packed pixels.
pub fn present(o: &PresentOpt, image: &[f32]) -> Vec<u32> {
    (0..o.out_height).flat_map(|y| (0..o.row).map(move |x| pixel(o, image, x, y))).collect()
}
