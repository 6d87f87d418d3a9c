// The stereo / scene rasterizer: one workgroup per (view, 64 x 64 tile), 64 threads, each owning an
// 8 x 8 block of pixels with its own depth and colour. Triangles are posed, culled, shaded (flat
// Lambert, one directional light + ambient) and projected CHUNK at a time into workgroup memory by
// all threads together, then every thread rasterizes them into its block. The ground is not
// triangles: each pixel's ray meets the plane z = 0 analytically (a checker), so nothing behind the
// camera needs clipping. Twin: src/cpu/raster.rs. Dispatcher: src/render/mod.rs.
//
// | binding | name     | shape                      | meaning                                      | unit    |
// |---------|----------|----------------------------|----------------------------------------------|---------|
// | 0       | opt      | RasterOpt                  | this launch: sizes, light, ground, grid      |         |
// | 1       | cams     | (n_cam) Camera             | the cameras the views cycle through          |         |
// | 2       | tris     | (n_tri) Tri                | the scene's triangles, each in its body frame | m      |
// | 3       | xpos     | (n_env, n_body, 3)         | body origins (kinematics)                    | m       |
// | 4       | xquat    | (n_env, n_body, 4)         | body orientations (kinematics)               | wxyz    |
// | 5       | box_pose | (n_env, 7)                 | the box's centre + orientation               | m, wxyz |
// | 6       | image    | (n_view, 3, height, width) | RGB in [0, 1] of this launch's views (out)   |         |

//!include shared/quat.wgsl
//!include shared/render.wgsl

@group(0) @binding(0) var<storage, read_write> opt: RasterOpt;
@group(0) @binding(1) var<storage, read_write> cams: array<Camera>;
@group(0) @binding(2) var<storage, read_write> tris: array<Tri>;
@group(0) @binding(3) var<storage, read_write> xpos: array<f32>;
@group(0) @binding(4) var<storage, read_write> xquat: array<f32>;
@group(0) @binding(5) var<storage, read_write> box_pose: array<f32>;
@group(0) @binding(6) var<storage, read_write> image: array<f32>;

const TILE: u32 = 64u;
const SUB: u32 = 8u;
const CHUNK: u32 = 256u;

// Staged triangles: three vertices (x, y in pixels, 1 / depth; w of the first = 1 / doubled area)
// and the packed shaded colour (0 = dropped: back face, behind the camera, or degenerate).
var<workgroup> screen: array<vec4<f32>, 768>;
var<workgroup> shade: array<u32, 256>;
// Loop bounds every thread must agree on (barriers sit inside the loops): n_tri, envs in the view.
var<workgroup> bounds: vec2<u32>;

fn lambert(cos_light: f32) -> f32 {
    return opt.ambient + (1.0 - opt.ambient) * max(cos_light, 0.0);
}

// The ground (or the sky) seen through pixel centre (x, y): (1 / depth, packed colour); depth 0 = sky.
fn ground(cam: Camera, x: f32, y: f32) -> vec2<u32> {
    let dir = cam.fwd + ((x - cam.cx) / cam.fx) * cam.right - ((y - cam.cy) / cam.fy) * cam.up;
    if dir.z < 0.0 {
        let t = -cam.pos.z / dir.z; // depth along fwd: dir's forward component is 1
        if t > 0.0 && t < opt.far {
            let hit = cam.pos + t * dir;
            let cell = i32(floor(hit.x / opt.checker)) + i32(floor(hit.y / opt.checker));
            let albedo = select(opt.ground_a, opt.ground_b, (cell & 1) != 0);
            return vec2<u32>(bitcast<u32>(1.0 / t), pack4x8unorm(vec4<f32>(albedo * lambert(opt.light.z), 1.0)));
        }
    }
    return vec2<u32>(bitcast<u32>(0.0), pack4x8unorm(vec4<f32>(opt.background, 1.0)));
}

// World point -> (x, y in pixels, 1 / depth, depth).
fn project(cam: Camera, w: vec3<f32>) -> vec4<f32> {
    let d = w - cam.pos;
    let z = dot(d, cam.fwd);
    return vec4<f32>(cam.cx + cam.fx * dot(d, cam.right) / z, cam.cy - cam.fy * dot(d, cam.up) / z, 1.0 / z, z);
}

// Twice the signed area of (a, b, p); positive when p is left of a -> b in pixel axes.
fn edge(a: vec2<f32>, b: vec2<f32>, p: vec2<f32>) -> f32 {
    return (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x);
}

// Poses, culls, shades and projects triangle t of environment env into slot i.
fn stage(t: u32, i: u32, env: u32, offset: vec3<f32>, cam: Camera) {
    shade[i] = 0u;
    if t >= opt.n_tri {
        return;
    }
    let tri = tris[t];
    var p: vec3<f32>;
    var q: vec4<f32>;
    if tri.body == opt.n_body {
        let k = env * 7u;
        p = vec3<f32>(box_pose[k], box_pose[k + 1u], box_pose[k + 2u]);
        q = vec4<f32>(box_pose[k + 3u], box_pose[k + 4u], box_pose[k + 5u], box_pose[k + 6u]);
    } else {
        let k = env * opt.n_body + tri.body;
        p = vec3<f32>(xpos[3u * k], xpos[3u * k + 1u], xpos[3u * k + 2u]);
        q = vec4<f32>(xquat[4u * k], xquat[4u * k + 1u], xquat[4u * k + 2u], xquat[4u * k + 3u]);
    }
    p += offset;
    let a = p + quat_rotate(q, tri.a);
    let b = p + quat_rotate(q, tri.b);
    let c = p + quat_rotate(q, tri.c);
    let n = normalize(cross(b - a, c - a));
    if !(dot(n, a - cam.pos) < 0.0) {
        return; // facing away (or not finite)
    }
    let sa = project(cam, a);
    var sb = project(cam, b);
    var sc = project(cam, c);
    if !(min(sa.w, min(sb.w, sc.w)) >= NEAR) {
        return;
    }
    var area = edge(sa.xy, sb.xy, sc.xy);
    if area < 0.0 {
        let s = sb;
        sb = sc;
        sc = s;
        area = -area;
    }
    if !(area > 1e-9) {
        return;
    }
    screen[3u * i] = vec4<f32>(sa.xyz, 1.0 / area);
    screen[3u * i + 1u] = vec4<f32>(sb.xyz, 0.0);
    screen[3u * i + 2u] = vec4<f32>(sc.xyz, 0.0);
    shade[i] = pack4x8unorm(vec4<f32>(tri.rgb * lambert(dot(n, opt.light)), 1.0));
}

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let tiles = opt.tiles_x * opt.tiles_y;
    let local_view = wid.x / tiles;
    let tile = wid.x % tiles;
    let view = opt.view0 + local_view;
    let cam = cams[view % opt.n_cam];
    let env0 = (view / opt.n_cam) * opt.env_per_view;
    if lid == 0u {
        let n = select(0u, min(opt.env_per_view, opt.n_env - env0), local_view < opt.n_view && env0 < opt.n_env);
        bounds = vec2<u32>(opt.n_tri, n);
    }
    let b = workgroupUniformLoad(&bounds);

    // This thread's block of pixels, and the part of it inside the image.
    let x0 = (tile % opt.tiles_x) * TILE + (lid % SUB) * SUB;
    let y0 = (tile / opt.tiles_x) * TILE + (lid / SUB) * SUB;
    let x_end = min(x0 + SUB, opt.width);
    let y_end = min(y0 + SUB, opt.height);
    var depth: array<f32, 64>;
    var color: array<u32, 64>;
    for (var y = y0; y < y_end; y++) {
        for (var x = x0; x < x_end; x++) {
            let g = ground(cam, f32(x) + 0.5, f32(y) + 0.5);
            let j = (y - y0) * SUB + (x - x0);
            depth[j] = bitcast<f32>(g.x);
            color[j] = g.y;
        }
    }

    for (var k = 0u; k < b.y; k++) {
        let col = k % opt.grid_cols;
        let row = k / opt.grid_cols;
        let offset = opt.spacing * vec3<f32>(0.5 * f32(opt.grid_rows - 1u) - f32(row), f32(col) - 0.5 * f32(opt.grid_cols - 1u), 0.0);
        for (var t0 = 0u; t0 < b.x; t0 += CHUNK) {
            for (var i = lid; i < CHUNK; i += 64u) {
                stage(t0 + i, i, env0 + k, offset, cam);
            }
            workgroupBarrier();
            let m = min(CHUNK, b.x - t0);
            for (var i = 0u; i < m; i++) {
                let rgb = shade[i];
                if rgb == 0u {
                    continue;
                }
                let sa = screen[3u * i];
                let sb = screen[3u * i + 1u];
                let sc = screen[3u * i + 2u];
                let lo = min(sa.xy, min(sb.xy, sc.xy));
                let hi = max(sa.xy, max(sb.xy, sc.xy));
                // Pixels whose centres lie in the bounding box, clipped to this block.
                let px0 = i32(max(ceil(lo.x - 0.5), f32(x0)));
                let px1 = i32(min(floor(hi.x - 0.5), f32(x_end) - 1.0));
                let py0 = i32(max(ceil(lo.y - 0.5), f32(y0)));
                let py1 = i32(min(floor(hi.y - 0.5), f32(y_end) - 1.0));
                for (var y = py0; y <= py1; y++) {
                    for (var x = px0; x <= px1; x++) {
                        let p = vec2<f32>(f32(x) + 0.5, f32(y) + 0.5);
                        let w0 = edge(sb.xy, sc.xy, p);
                        let w1 = edge(sc.xy, sa.xy, p);
                        let w2 = edge(sa.xy, sb.xy, p);
                        if w0 >= 0.0 && w1 >= 0.0 && w2 >= 0.0 {
                            let iz = (w0 * sa.z + w1 * sb.z + w2 * sc.z) * sa.w;
                            let j = u32(y - i32(y0)) * SUB + u32(x - i32(x0));
                            if iz > depth[j] {
                                depth[j] = iz;
                                color[j] = rgb;
                            }
                        }
                    }
                }
            }
            workgroupBarrier();
        }
    }

    if local_view >= opt.n_view {
        return;
    }
    let plane = opt.width * opt.height;
    for (var y = y0; y < y_end; y++) {
        for (var x = x0; x < x_end; x++) {
            let c = unpack4x8unorm(color[(y - y0) * SUB + (x - x0)]);
            let k = local_view * 3u * plane + y * opt.width + x;
            image[k] = c.x;
            image[k + plane] = c.y;
            image[k + 2u * plane] = c.z;
        }
    }
}
