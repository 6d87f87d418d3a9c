// The viewer's copy of rendered views into a window. Rust mirror: src/layout/present.rs (layout
// checked by a test).

// The views of one image (n_view, 3 n_cam, height, width) laid out as a mosaic: views on a grid of
// `cols` columns, each view's cameras side by side; the mosaic drawn at (x0, y0) in the window,
// `scale` window pixels per mosaic pixel (nearest sample). Output rows are `row` pixels apart (the
// window's width rounded up to the 256-byte row alignment of a buffer-to-texture copy).
struct PresentOpt {
    width: u32,
    height: u32,
    n_view: u32,
    n_cam: u32,
    cols: u32,
    out_width: u32,
    out_height: u32,
    row: u32,
    x0: f32,
    y0: f32,
    scale: f32,
    // 1: each pixel's bytes are blue, green, red, alpha (the surface's order); 0: red first.
    bgra: u32,
    // The colour around the mosaic, packed as the output is.
    background: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}
