// The viewer's frame: rendered views (planar float RGB) to the window's 8-bit pixels, laid out and
// scaled as PresentOpt says. One thread per output pixel, striding over the frame when it has more
// pixels than one dispatch has threads. Dispatcher: src/viewer/present.rs; twin: src/twin/present.rs.
//
// | binding | name  | shape                          | meaning                                   | unit |
// |---------|-------|--------------------------------|-------------------------------------------|------|
// | 0       | opt   | PresentOpt                     | the layout                                |      |
// | 1       | image | (n_view, 3 n_cam, height, width) | RGB in [0, 1] (the rasterizer's output) |      |
// | 2       | frame | (out_height, row)              | packed 8-bit pixels of the window (out)   |      |

//!include shared/present.wgsl

@group(0) @binding(0) var<storage, read_write> opt: PresentOpt;
// A grid cell without a view: black, as in the videos' and the saved frames' tiles.
const EMPTY: u32 = 0xff000000u;
@group(0) @binding(1) var<storage, read_write> image: array<f32>;
@group(0) @binding(2) var<storage, read_write> frame: array<u32>;

fn pixel(x: u32, y: u32) -> u32 {
    // The mosaic pixel under this pixel's centre.
    let mx = floor((f32(x) + 0.5 - opt.x0) / opt.scale);
    let my = floor((f32(y) + 0.5 - opt.y0) / opt.scale);
    let view_w = opt.n_cam * opt.width;
    let rows = (opt.n_view + opt.cols - 1u) / opt.cols;
    if x >= opt.out_width || mx < 0.0 || my < 0.0 || mx >= f32(opt.cols * view_w) || my >= f32(rows * opt.height) {
        return opt.background;
    }
    let ux = u32(mx);
    let uy = u32(my);
    let view = (uy / opt.height) * opt.cols + ux / view_w;
    if view >= opt.n_view {
        return EMPTY;
    }
    let cam = (ux % view_w) / opt.width;
    let plane = opt.width * opt.height;
    let at = (view * 3u * opt.n_cam + 3u * cam) * plane + (uy % opt.height) * opt.width + ux % opt.width;
    var rgb = vec3<f32>(image[at], image[at + plane], image[at + 2u * plane]);
    if opt.bgra == 1u {
        rgb = rgb.bgr;
    }
    return pack4x8unorm(vec4<f32>(rgb, 1.0));
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let total = opt.row * opt.out_height;
    for (var p = gid.x; p < total; p += groups.x * 64u) {
        frame[p] = pixel(p % opt.row, p / opt.row);
    }
}
