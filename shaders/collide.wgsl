// Narrow phase, one thread per environment: the contact points of the box with the ground (when it is
// free) and of the robot's collision geoms with the box and with the ground, at the input qpos.
// CPU twin: src/twin/collide.rs. Dispatcher: src/sim/collide.rs, which writes this stage's `fn main`
// for the model's tree (src/sim/tree.rs says why): the kinematics, begin(), then box_geom() or
// round_geom() for each geom in the buffer, with the geom's body a literal, and ncon. Solved by
// solve.wgsl.
//
// Pairs, by primitive (every point closer than MARGIN counts: a speculative contact the solver may
// close this substep but not cross):
// - box-plane: the box's 8 corners.
// - capsule-plane: the segment's 2 end spheres (a cylinder counts as the capsule of its radius and
//   half height: it is rounded by at most its radius at the rims).
// - box-box: each box's corners against the other's faces (point-face; edge-edge crossings are not
//   found: a finger pad pressed on the box meets it with corners).
// - capsule-box: spheres at the segment's ends and middle against the box.
// The box's ground contacts come first, then each geom's with the box and the ground, in model order,
// until MAX_CON are found; the rest are dropped. No self-collision of the arm.
//
// | binding | name     | shape               | meaning                                      | unit    |
// |---------|----------|---------------------|----------------------------------------------|---------|
// | 0       | dims     | Dims                | n_env, n_body, nq                            |         |
// | 1       | bodies   | (n_body) Body       | the model                                    |         |
// | 2       | geoms    | (n_geom) Geom       | collision geoms of bodies that move          |         |
// | 3       | opt      | Opt                 | friction                                     |         |
// | 4       | qpos     | (n_env, nq)         | joint positions (in)                         | rad, m  |
// | 5       | boxes    | (n_env) FreeBox     | size, friction, free                         |         |
// | 6       | box_pose | (n_env, 7)          | centre + orientation (in)                    | m, wxyz |
// | 7       | contacts | (n_env, MAX_CON)    | Contact (out; the first ncon are valid)      |         |
// | 8       | ncon     | (n_env) u32         | contacts found (out)                         |         |

//!include shared/quat.wgsl
//!include shared/model.wgsl

@group(0) @binding(0) var<storage, read_write> dims: Dims;
@group(0) @binding(1) var<storage, read_write> bodies: array<Body>;

@group(0) @binding(2) var<storage, read_write> geoms: array<Geom>;
@group(0) @binding(3) var<storage, read_write> opt: Opt;
@group(0) @binding(4) var<storage, read_write> qpos: array<f32>;
@group(0) @binding(5) var<storage, read_write> boxes: array<FreeBox>;
@group(0) @binding(6) var<storage, read_write> box_pose: array<f32>;
@group(0) @binding(7) var<storage, read_write> contacts: array<Contact>;
@group(0) @binding(8) var<storage, read_write> ncon: array<u32>;

const MARGIN: f32 = 0.002;

var<private> env_id: u32;
var<private> n_found: u32;
// This environment's box (begin()): centre, orientation, friction against the arm, reach.
var<private> bx: FreeBox;
var<private> bc: vec3<f32>;
var<private> br: vec4<f32>;
var<private> mu_box: f32;
var<private> box_reach: f32;
const UP = vec3<f32>(0.0, 0.0, 1.0);

fn add_contact(p: vec3<f32>, dist: f32, n: vec3<f32>, mu: f32, a: i32, b: i32, key: u32) {
    if dist >= MARGIN || n_found >= MAX_CON {
        return;
    }
    contacts[env_id * MAX_CON + n_found] = Contact(vec4<f32>(p, dist), vec4<f32>(n, mu), a, b, key, 0u);
    n_found++;
}

// Corner k (0..8) of a box with centre c, orientation r and half extents e.
fn corner(c: vec3<f32>, r: vec4<f32>, e: vec3<f32>, k: u32) -> vec3<f32> {
    let s = vec3<f32>(f32(k & 1u), f32((k >> 1u) & 1u), f32((k >> 2u) & 1u)) * 2.0 - 1.0;
    return c + quat_rotate(r, e * s);
}

// Point p against the faces of box (c, r, e): the face it is least deep behind (or nearest outside).
// Returns the outward unit normal (xyz) and the signed distance (w, < 0 inside); w >= MARGIN when p
// is not near the box.
fn point_box(p: vec3<f32>, c: vec3<f32>, r: vec4<f32>, e: vec3<f32>) -> vec4<f32> {
    let l = quat_rotate(quat_conj(r), p - c);
    let pen = e - abs(l);
    if min(pen.x, min(pen.y, pen.z)) <= -MARGIN {
        return vec4<f32>(0.0, 0.0, 1.0, MARGIN);
    }
    var axis = vec3<f32>(1.0, 0.0, 0.0);
    var d = pen.x;
    if pen.y < d {
        axis = vec3<f32>(0.0, 1.0, 0.0);
        d = pen.y;
    }
    if pen.z < d {
        axis = vec3<f32>(0.0, 0.0, 1.0);
        d = pen.z;
    }
    return vec4<f32>(quat_rotate(r, axis * sign(dot(l, axis) + 1e-30)), -d);
}

// Sphere (s, radius) against box (c, r, e): normal from the box to the sphere, signed gap, the
// point on the box's surface.
fn sphere_box(s: vec3<f32>, radius: f32, c: vec3<f32>, r: vec4<f32>, e: vec3<f32>, mu: f32, body: i32, key: u32) {
    let l = quat_rotate(quat_conj(r), s - c);
    let k = clamp(l, -e, e);
    let d = l - k;
    let len = length(d);
    if len > 0.0 {
        add_contact(c + quat_rotate(r, k), len - radius, quat_rotate(r, d / len), mu, CON_BOX, body, key);
        return;
    }
    let f = point_box(s, c, r, e); // the centre is inside: out through the nearest face
    add_contact(s + f.xyz * (-f.w), f.w - radius, f.xyz, mu, CON_BOX, body, key);
}

// This environment's box, and its corners against the ground where it is free.
fn begin(env: u32) {
    env_id = env;
    n_found = 0u;
    bx = boxes[env];
    bc = vec3<f32>(box_pose[env * 7u], box_pose[env * 7u + 1u], box_pose[env * 7u + 2u]);
    br = vec4<f32>(box_pose[env * 7u + 3u], box_pose[env * 7u + 4u], box_pose[env * 7u + 5u], box_pose[env * 7u + 6u]);
    mu_box = max(bx.friction, opt.friction);
    if bx.free != 0u {
        for (var k = 0u; k < 8u; k++) {
            let p = corner(bc, br, bx.half, k);
            add_contact(p, p.z, UP, mu_box, CON_GROUND, CON_BOX, k);
        }
    }
    box_reach = length(bx.half) + MARGIN;
}

// Geom g, a box at world pose (gc, gr), against the box and the ground.
fn box_geom(g: u32, gc: vec3<f32>, gr: vec4<f32>) {
    let geom = geoms[g];
    if (geom.flags & GEOM_COLLIDE) == 0u {
        return;
    }
    let b = i32(geom.body);
    let e = geom.size.xyz;
    if length(gc - bc) < box_reach + length(geom.size.xyz) + geom.size.x {
        for (var k = 0u; k < 8u; k++) {
            let p = corner(gc, gr, e, k);
            let f = point_box(p, bc, br, bx.half);
            add_contact(p, f.w, f.xyz, mu_box, CON_BOX, b, contact_key(g, k));
        }
        for (var k = 0u; k < 8u; k++) {
            let p = corner(bc, br, bx.half, k);
            let f = point_box(p, gc, gr, e);
            add_contact(p, f.w, -f.xyz, mu_box, CON_BOX, b, contact_key(g, 8u + k));
        }
    }
    if gc.z < length(e) + MARGIN {
        for (var k = 0u; k < 8u; k++) {
            let p = corner(gc, gr, e, k);
            add_contact(p, p.z, UP, opt.friction, CON_GROUND, b, contact_key(g, 16u + k));
        }
    }
}

// Geom g, a sphere (one centre) or a capsule or cylinder (the segment along local z), at world pose
// (gc, gr), against the box and the ground.
fn round_geom(g: u32, gc: vec3<f32>, gr: vec4<f32>) {
    let geom = geoms[g];
    if (geom.flags & GEOM_COLLIDE) == 0u {
        return;
    }
    let b = i32(geom.body);
    let radius = geom.size.x;
    let half = select(geom.size.y, 0.0, geom.kind == GEOM_SPHERE);
    let axis = quat_rotate(gr, vec3<f32>(0.0, 0.0, half));
    if length(gc - bc) < box_reach + length(geom.size.xyz) + geom.size.x {
        sphere_box(gc - axis, radius, bc, br, bx.half, mu_box, b, contact_key(g, 0u));
        if half > 0.0 {
            sphere_box(gc, radius, bc, br, bx.half, mu_box, b, contact_key(g, 1u));
            sphere_box(gc + axis, radius, bc, br, bx.half, mu_box, b, contact_key(g, 2u));
        }
    }
    let near_ground = gc.z < half + radius + MARGIN;
    for (var k = 0u; near_ground && k < select(2u, 1u, half == 0.0); k++) {
        let s = gc + axis * select(-1.0, 1.0, k == 1u);
        add_contact(s - UP * radius, s.z - radius, UP, opt.friction, CON_GROUND, b, contact_key(g, 16u + k));
    }
}
