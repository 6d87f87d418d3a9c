// The stereo / scene rasterizer: one workgroup per (view, 64 x 64 tile) of 64 threads, a visibility
// buffer in workgroup memory. Per environment in the view: every thread takes triangles t = lid,
// lid + 64, ..., poses, culls and projects one, and folds each pixel it covers into the buffer with
// atomicMax of (quantised 1 / depth, t + 1), so the nearest triangle wins whatever the order (ties
// to the higher index: the result is deterministic). Then each thread resolves its 64 pixels: the
// winning triangle's flat Lambert shade (one directional light + ambient, kept per triangle in
// workgroup memory as it is rasterized) if it is nearer than what the pixel already shows. The ground is not triangles: each pixel's ray meets z = 0 analytically
// (a checker), so nothing behind the camera needs clipping. Before an environment's triangles, the
// threads test each body's bounding sphere (radius: its farthest vertex) against the tile's frustum,
// and triangles of bodies that cannot show are skipped before they are posed: in a scene view of
// many environments most of them lie outside most tiles. The culling is conservative, so the image
// is the same as without it; the twin (src/twin/raster.rs) draws every triangle. Dispatcher:
// src/render/mod.rs.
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
// | 7       | radii    | (n_body + 1)               | bodies' (then the box's) bounding radii      | m       |

//!include shared/quat.wgsl
//!include shared/render.wgsl

@group(0) @binding(0) var<storage, read_write> opt: RasterOpt;
@group(0) @binding(1) var<storage, read_write> cams: array<Camera>;
@group(0) @binding(2) var<storage, read_write> tris: array<Tri>;
@group(0) @binding(3) var<storage, read_write> xpos: array<f32>;
@group(0) @binding(4) var<storage, read_write> xquat: array<f32>;
@group(0) @binding(5) var<storage, read_write> box_pose: array<f32>;
@group(0) @binding(6) var<storage, read_write> image: array<f32>;
@group(0) @binding(7) var<storage, read_write> radii: array<f32>;

const TILE: u32 = 64u;
const THREADS: u32 = 64u;
// Pixels of a tile each thread resolves: lid, lid + 64, ...
const PER_THREAD: u32 = 64u;

// Per tile pixel: (quantised 1 / depth) << TRI_BITS | (triangle + 1); 0 = no triangle.
var<workgroup> vis: array<atomic<u32>, 4096>;
// Per triangle facing the camera: its packed shaded colour in this environment.
var<workgroup> shade: array<u32, MAX_TRI>;
// Loop bounds every thread must agree on (barriers sit inside the loop): n_tri, envs in the view.
var<workgroup> bounds: vec2<u32>;
// Bit b: body b (b = n_body: the box) of the current environment may show in this tile.
var<workgroup> visible: array<atomic<u32>, MASK_WORDS>;
// Whether any of them may: the environment is skipped (clear, raster, resolve) when none may.
var<workgroup> shown: u32;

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

// Body b's (b = n_body: the box's) pose in environment env: origin, orientation.
fn body_pose(b: u32, env: u32) -> array<vec4<f32>, 2> {
    var p: vec3<f32>;
    var q: vec4<f32>;
    if b == opt.n_body {
        let k = env * 7u;
        p = vec3<f32>(box_pose[k], box_pose[k + 1u], box_pose[k + 2u]);
        q = vec4<f32>(box_pose[k + 3u], box_pose[k + 4u], box_pose[k + 5u], box_pose[k + 6u]);
    } else {
        let k = env * opt.n_body + b;
        p = vec3<f32>(xpos[3u * k], xpos[3u * k + 1u], xpos[3u * k + 2u]);
        q = vec4<f32>(xquat[4u * k], xquat[4u * k + 1u], xquat[4u * k + 2u], xquat[4u * k + 3u]);
    }
    return array<vec4<f32>, 2>(vec4<f32>(p, 0.0), q);
}

// Triangle t of environment env in the world, shifted by its grid offset.
fn posed(t: u32, env: u32, offset: vec3<f32>) -> array<vec3<f32>, 3> {
    let tri = tris[t];
    let pose = body_pose(tri.body, env);
    let p = pose[0].xyz + offset;
    let q = pose[1];
    return array<vec3<f32>, 3>(p + quat_rotate(q, tri.a), p + quat_rotate(q, tri.b), p + quat_rotate(q, tri.c));
}

// The ray through pixel-space point (x, y) (not normalised; its forward component is 1).
fn ray(cam: Camera, x: f32, y: f32) -> vec3<f32> {
    return cam.fwd + ((x - cam.cx) / cam.fx) * cam.right - ((y - cam.cy) / cam.fy) * cam.up;
}

// The tile's frustum: the inward unit normals of its four side planes (all through the camera).
fn tile_planes(cam: Camera, x0: f32, y0: f32, x1: f32, y1: f32) -> array<vec3<f32>, 4> {
    let inside = ray(cam, 0.5 * (x0 + x1), 0.5 * (y0 + y1));
    var n = array<vec3<f32>, 4>(
        cross(ray(cam, x0, cam.cy), cam.up),
        cross(ray(cam, x1, cam.cy), cam.up),
        cross(ray(cam, cam.cx, y0), cam.right),
        cross(ray(cam, cam.cx, y1), cam.right),
    );
    for (var i = 0u; i < 4u; i++) {
        n[i] = normalize(n[i]) * select(1.0, -1.0, dot(n[i], inside) < 0.0);
    }
    return n;
}

// Whether a sphere (centre c, radius r) may meet the frustum: not wholly outside a side plane, nor
// wholly nearer than NEAR.
fn may_show(cam: Camera, planes: array<vec3<f32>, 4>, c: vec3<f32>, r: f32) -> bool {
    let d = c - cam.pos;
    var out = dot(d, cam.fwd) + r < NEAR;
    for (var i = 0u; i < 4u; i++) {
        out = out || dot(planes[i], d) < -r;
    }
    return !out;
}

fn normal(v: array<vec3<f32>, 3>) -> vec3<f32> {
    return normalize(cross(v[1] - v[0], v[2] - v[0]));
}

// Folds triangle t of environment env into the visibility buffer of the tile at (tx0, ty0) whose
// pixels inside the image are x < x_end, y < y_end.
fn raster(t: u32, env: u32, offset: vec3<f32>, cam: Camera, tx0: u32, ty0: u32, x_end: u32, y_end: u32) {
    let body = tris[t].body;
    if (atomicLoad(&visible[body / 32u]) & (1u << (body % 32u))) == 0u {
        return;
    }
    let v = posed(t, env, offset);
    let n = normal(v);
    if !(dot(n, v[0] - cam.pos) < 0.0) {
        return; // facing away (or not finite)
    }
    shade[t] = pack4x8unorm(vec4<f32>(tris[t].rgb * lambert(dot(n, opt.light)), 1.0));
    let sa = project(cam, v[0]);
    var sb = project(cam, v[1]);
    var sc = project(cam, v[2]);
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
    let inv_area = 1.0 / area;
    let lo = min(sa.xy, min(sb.xy, sc.xy));
    let hi = max(sa.xy, max(sb.xy, sc.xy));
    // Pixels whose centres lie in the bounding box, clipped to the tile.
    let px0 = i32(max(ceil(lo.x - 0.5), f32(tx0)));
    let px1 = i32(min(floor(hi.x - 0.5), f32(x_end) - 1.0));
    let py0 = i32(max(ceil(lo.y - 0.5), f32(ty0)));
    let py1 = i32(min(floor(hi.y - 0.5), f32(y_end) - 1.0));
    for (var y = py0; y <= py1; y++) {
        for (var x = px0; x <= px1; x++) {
            let p = vec2<f32>(f32(x) + 0.5, f32(y) + 0.5);
            let w0 = edge(sb.xy, sc.xy, p);
            let w1 = edge(sc.xy, sa.xy, p);
            let w2 = edge(sa.xy, sb.xy, p);
            if w0 >= 0.0 && w1 >= 0.0 && w2 >= 0.0 {
                let iz = (w0 * sa.z + w1 * sb.z + w2 * sc.z) * inv_area;
                let key = (u32(min(iz * DEPTH_SCALE, DEPTH_MAX)) << TRI_BITS) | (t + 1u);
                atomicMax(&vis[u32(y - i32(ty0)) * TILE + u32(x - i32(tx0))], key);
            }
        }
    }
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

    let tx0 = (tile % opt.tiles_x) * TILE;
    let ty0 = (tile / opt.tiles_x) * TILE;
    let x_end = min(tx0 + TILE, opt.width);
    let y_end = min(ty0 + TILE, opt.height);
    let planes = tile_planes(cam, f32(tx0), f32(ty0), f32(x_end), f32(y_end));
    // This thread's pixels: tile pixel j = lid + 64 r is (tx0 + j % 64, ty0 + j / 64), i.e. row r.
    var depth: array<f32, PER_THREAD>;
    var color: array<u32, PER_THREAD>;
    for (var r = 0u; r < PER_THREAD; r++) {
        let g = ground(cam, f32(tx0 + lid) + 0.5, f32(ty0 + r) + 0.5);
        depth[r] = bitcast<f32>(g.x);
        color[r] = g.y;
    }

    for (var k = 0u; k < b.y; k++) {
        let col = k % opt.grid_cols;
        let row = k / opt.grid_cols;
        let offset = opt.spacing * vec3<f32>(0.5 * f32(opt.grid_rows - 1u) - f32(row), f32(col) - 0.5 * f32(opt.grid_cols - 1u), 0.0);
        let env = env0 + k;
        if lid < MASK_WORDS {
            atomicStore(&visible[lid], 0u);
        }
        workgroupBarrier();
        for (var body = lid; body <= opt.n_body; body += THREADS) {
            let pose = body_pose(body, env);
            if may_show(cam, planes, pose[0].xyz + offset, radii[body]) {
                atomicOr(&visible[body / 32u], 1u << (body % 32u));
            }
        }
        workgroupBarrier();
        if lid == 0u {
            var any = 0u;
            for (var i = 0u; i < MASK_WORDS; i++) {
                any |= atomicLoad(&visible[i]);
            }
            shown = any;
        }
        if workgroupUniformLoad(&shown) == 0u {
            continue; // nothing of this environment in the tile
        }
        for (var r = 0u; r < PER_THREAD; r++) {
            atomicStore(&vis[lid + THREADS * r], 0u);
        }
        workgroupBarrier();
        for (var t = lid; t < b.x; t += THREADS) {
            raster(t, env, offset, cam, tx0, ty0, x_end, y_end);
        }
        workgroupBarrier();
        for (var r = 0u; r < PER_THREAD; r++) {
            let key = atomicLoad(&vis[lid + THREADS * r]);
            if key != 0u {
                let iz = f32(key >> TRI_BITS) / DEPTH_SCALE;
                if iz > depth[r] {
                    depth[r] = iz;
                    color[r] = shade[(key & TRI_MASK) - 1u];
                }
            }
        }
        workgroupBarrier();
    }

    let x = tx0 + lid;
    if local_view >= opt.n_view || x >= x_end {
        return;
    }
    let plane = opt.width * opt.height;
    for (var r = 0u; r < PER_THREAD; r++) {
        let y = ty0 + r;
        if y < y_end {
            let c = unpack4x8unorm(color[r]);
            let k = local_view * 3u * plane + y * opt.width + x;
            image[k] = c.x;
            image[k + plane] = c.y;
            image[k + 2u * plane] = c.z;
        }
    }
}
