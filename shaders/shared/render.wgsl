// The rasterizer's model and options. Rust mirrors: src/layout/render.rs (layouts checked by a test).

// One triangle of the tessellated scene, in its body's frame, wound counter-clockwise seen from
// outside. body == RasterOpt.n_body: the task's box, posed by box_pose.
struct Tri {
    a: vec3<f32>,
    body: u32,
    b: vec3<f32>,
    pad0: u32,
    c: vec3<f32>,
    pad1: u32,
    rgb: vec3<f32>,
    pad2: u32,
}

// A pinhole camera, precomputed on the host: orthonormal right / up / forward, focal lengths and
// principal point in pixels. Pixel (x, y) has its centre at (x + 0.5, y + 0.5), y down.
struct Camera {
    pos: vec3<f32>,
    fx: f32,
    right: vec3<f32>,
    fy: f32,
    up: vec3<f32>,
    cx: f32,
    fwd: vec3<f32>,
    cy: f32,
}

// One launch: views view0 .. view0 + n_view of the image batch. View v shows, through camera
// v % n_cam, environments (v / n_cam) * env_per_view + k, k < env_per_view, the k-th placed on a
// grid_rows x grid_cols grid spacing apart (centred on the origin).
struct RasterOpt {
    light: vec3<f32>,
    ambient: f32,
    ground_a: vec3<f32>,
    checker: f32,
    ground_b: vec3<f32>,
    far: f32,
    background: vec3<f32>,
    spacing: f32,
    n_env: u32,
    n_body: u32,
    n_tri: u32,
    n_cam: u32,
    width: u32,
    height: u32,
    tiles_x: u32,
    tiles_y: u32,
    env_per_view: u32,
    grid_cols: u32,
    grid_rows: u32,
    view0: u32,
    n_view: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

// Nearest depth drawn (m): a triangle with a vertex closer than this to the camera plane is dropped.
const NEAR: f32 = 0.01;

// The visibility key of a pixel: 1 / depth (at most 1 / NEAR) quantised to 20 bits above the
// triangle's index + 1 in 12 bits. Resolution in 1 / depth: 1e-4 / m (0.1 mm at 1 m, 1.2 mm at
// 3.5 m). An environment holds at most MAX_TRI triangles (their colours sit in workgroup memory).
const MAX_TRI: u32 = 2048u;
const TRI_BITS: u32 = 12u;
// Words of the raster's per-tile body mask: at most 32 MASK_WORDS bodies, the box included.
const MASK_WORDS: u32 = 4u;
const TRI_MASK: u32 = 4095u;
const DEPTH_MAX: f32 = 1048575.0;
const DEPTH_SCALE: f32 = 10485.75; // DEPTH_MAX * NEAR
