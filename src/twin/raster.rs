//! Twin of shaders/raster.wgsl: the same views, pixel centres, culling, visibility keys and shading,
//! a whole view at a time instead of in tiles, triangles in order instead of atomically.

use super::math::{V3, add, cross, dot, quat_rotate, scale, sub};
use crate::layout::render::{Camera, DEPTH_MAX, DEPTH_SCALE, NEAR, RasterOpt, TRI_BITS, TRI_MASK, Tri};

/// WGSL pack4x8unorm of (rgb, 1): floor(0.5 + 255 clamp(x, 0, 1)) per byte, red lowest.
fn pack(rgb: V3) -> u32 {
    let b = |x: f32| (0.5 + 255.0 * x.clamp(0.0, 1.0)).floor() as u32;
    b(rgb[0]) | b(rgb[1]) << 8 | b(rgb[2]) << 16 | 255 << 24
}

fn lambert(o: &RasterOpt, cos_light: f32) -> f32 {
    o.ambient + (1.0 - o.ambient) * cos_light.max(0.0)
}

fn ground(o: &RasterOpt, cam: &Camera, x: f32, y: f32) -> (f32, u32) {
    let dir = add(add(cam.fwd, scale(cam.right, (x - cam.cx) / cam.fx)), scale(cam.up, -((y - cam.cy) / cam.fy)));
    if dir[2] < 0.0 {
        let t = -cam.pos[2] / dir[2];
        if t > 0.0 && t < o.far {
            let hit = add(cam.pos, scale(dir, t));
            let cell = (hit[0] / o.checker).floor() as i32 + (hit[1] / o.checker).floor() as i32;
            let albedo = if cell & 1 != 0 { o.ground_b } else { o.ground_a };
            return (1.0 / t, pack(scale(albedo, lambert(o, o.light[2]))));
        }
    }
    (0.0, pack(o.background))
}

/// (x, y in pixels, 1 / depth, depth).
fn project(cam: &Camera, w: V3) -> [f32; 4] {
    let d = sub(w, cam.pos);
    let z = dot(d, cam.fwd);
    [cam.cx + cam.fx * dot(d, cam.right) / z, cam.cy - cam.fy * dot(d, cam.up) / z, 1.0 / z, z]
}

fn edge(a: [f32; 4], b: [f32; 4], p: [f32; 2]) -> f32 {
    (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
}

/// Triangle t of environment env in the world, shifted by its grid offset.
fn posed(o: &RasterOpt, t: &Tri, env: usize, offset: V3, xpos: &[f32], xquat: &[f32], box_pose: &[f32]) -> [V3; 3] {
    let (p, q) = if t.body == o.n_body {
        let k = env * 7;
        ([box_pose[k], box_pose[k + 1], box_pose[k + 2]], [box_pose[k + 3], box_pose[k + 4], box_pose[k + 5], box_pose[k + 6]])
    } else {
        let k = env * o.n_body as usize + t.body as usize;
        ([xpos[3 * k], xpos[3 * k + 1], xpos[3 * k + 2]], [xquat[4 * k], xquat[4 * k + 1], xquat[4 * k + 2], xquat[4 * k + 3]])
    };
    let p = add(p, offset);
    [t.a, t.b, t.c].map(|v| add(p, quat_rotate(q, v)))
}

fn normal([a, b, c]: [V3; 3]) -> V3 {
    let n = cross(sub(b, a), sub(c, a));
    scale(n, 1.0 / dot(n, n).sqrt())
}

/// Folds triangle `ti` into the view's visibility keys `vis` (height, width), as the shader's atomicMax.
fn raster_tri(o: &RasterOpt, ti: usize, v: [V3; 3], cam: &Camera, vis: &mut [u32]) {
    let (w, h) = (o.width as usize, o.height as usize);
    if !(dot(normal(v), sub(v[0], cam.pos)) < 0.0) {
        return;
    }
    let [sa, mut sb, mut sc] = v.map(|p| project(cam, p));
    if !(sa[3].min(sb[3]).min(sc[3]) >= NEAR) {
        return;
    }
    let mut area = edge(sa, sb, [sc[0], sc[1]]);
    if area < 0.0 {
        std::mem::swap(&mut sb, &mut sc);
        area = -area;
    }
    if !(area > 1e-9) {
        return;
    }
    let inv_area = 1.0 / area;
    let lo = [0, 1].map(|i| sa[i].min(sb[i].min(sc[i])));
    let hi = [0, 1].map(|i| sa[i].max(sb[i].max(sc[i])));
    let x0 = (lo[0] - 0.5).ceil().max(0.0) as i32;
    let x1 = (hi[0] - 0.5).floor().min(w as f32 - 1.0) as i32;
    let y0 = (lo[1] - 0.5).ceil().max(0.0) as i32;
    let y1 = (hi[1] - 0.5).floor().min(h as f32 - 1.0) as i32;
    for y in y0..=y1 {
        for x in x0..=x1 {
            let p = [x as f32 + 0.5, y as f32 + 0.5];
            let (w0, w1, w2) = (edge(sb, sc, p), edge(sc, sa, p), edge(sa, sb, p));
            if w0 >= 0.0 && w1 >= 0.0 && w2 >= 0.0 {
                let iz = (w0 * sa[2] + w1 * sb[2] + w2 * sc[2]) * inv_area;
                let key = ((iz * DEPTH_SCALE).min(DEPTH_MAX) as u32) << TRI_BITS | (ti as u32 + 1);
                let j = y as usize * w + x as usize;
                vis[j] = vis[j].max(key);
            }
        }
    }
}

/// Renders views o.view0 .. o.view0 + o.n_view into `image` (n_view, 3, height, width), as one
/// launch of the shader does.
pub fn raster(o: &RasterOpt, cams: &[Camera], tris: &[Tri], xpos: &[f32], xquat: &[f32], box_pose: &[f32], image: &mut [f32]) {
    let (w, h) = (o.width as usize, o.height as usize);
    let plane = w * h;
    for lv in 0..o.n_view as usize {
        let view = o.view0 as usize + lv;
        let cam = &cams[view % o.n_cam as usize];
        let env0 = (view / o.n_cam as usize) * o.env_per_view as usize;
        let n_env = if env0 < o.n_env as usize { (o.env_per_view as usize).min(o.n_env as usize - env0) } else { 0 };
        let mut px: Vec<(f32, u32)> = (0..plane).map(|i| ground(o, cam, (i % w) as f32 + 0.5, (i / w) as f32 + 0.5)).collect();
        for k in 0..n_env {
            let (col, row) = (k as u32 % o.grid_cols, k as u32 / o.grid_cols);
            let offset = scale([0.5 * (o.grid_rows - 1) as f32 - row as f32, col as f32 - 0.5 * (o.grid_cols - 1) as f32, 0.0], o.spacing);
            let env = env0 + k;
            let mut vis = vec![0u32; plane];
            for (ti, t) in tris.iter().enumerate() {
                raster_tri(o, ti, posed(o, t, env, offset, xpos, xquat, box_pose), cam, &mut vis);
            }
            for (j, &key) in vis.iter().enumerate() {
                if key != 0 {
                    let iz = (key >> TRI_BITS) as f32 / DEPTH_SCALE;
                    if iz > px[j].0 {
                        let t = &tris[((key & TRI_MASK) - 1) as usize];
                        let n = normal(posed(o, t, env, offset, xpos, xquat, box_pose));
                        px[j] = (iz, pack(scale(t.rgb, lambert(o, dot(n, o.light)))));
                    }
                }
            }
        }
        for (j, &(_, rgb)) in px.iter().enumerate() {
            for c in 0..3 {
                image[(lv * 3 + c) * plane + j] = ((rgb >> (8 * c)) & 255) as f32 / 255.0;
            }
        }
    }
}
