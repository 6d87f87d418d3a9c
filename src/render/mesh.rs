//! Tessellation of the scene's primitives into one shared triangle list (each triangle in its body's
//! frame, counter-clockwise seen from outside), built once per model: the robot's visual geoms and
//! the task's box. The ground is drawn analytically by the rasterizer, not from triangles.

use crate::layout::model::{GEOM_BOX, GEOM_CAPSULE, GEOM_CYLINDER, GEOM_SPHERE, GEOM_VISUAL, Geom};
use crate::layout::render::Tri;
use crate::model::Model;
use glam::DVec3;

/// Segments around the axis of capsules, cylinders and spheres.
pub const SEGMENTS: usize = 8;
/// Latitude bands per hemisphere of capsules and spheres.
pub const RINGS: usize = 2;

type V3 = DVec3;

/// The visual geoms of `model` (bodies 0..n_body) and a box of `box_half` extents, coloured
/// `box_rgb`, on body index n_body (posed by box_pose).
pub fn scene(model: &Model, box_half: [f32; 3], box_rgb: [f32; 3]) -> Vec<Tri> {
    let mut tris = Vec::new();
    for g in model.geoms.iter().filter(|g| g.flags & GEOM_VISUAL != 0) {
        let rgb = [g.rgba[0], g.rgba[1], g.rgba[2]];
        push(&mut tris, g.body, rgb, &geom_triangles(g));
    }
    push(&mut tris, model.n_body() as u32, box_rgb, &box_triangles(DVec3::from_array(box_half.map(f64::from))));
    tris
}

fn push(out: &mut Vec<Tri>, body: u32, rgb: [f32; 3], tris: &[[V3; 3]]) {
    let f = |v: V3| v.as_vec3().to_array();
    out.extend(tris.iter().map(|&[a, b, c]| Tri { a: f(a), body, b: f(b), pad0: 0, c: f(c), pad1: 0, rgb, pad2: 0 }));
}

/// A geom's triangles in its body's frame.
pub fn geom_triangles(g: &Geom) -> Vec<[V3; 3]> {
    let s = g.size.map(f64::from);
    let local = match g.kind {
        GEOM_BOX => box_triangles(DVec3::new(s[0], s[1], s[2])),
        GEOM_CAPSULE => lathe(&capsule_profile(s[0], s[1])),
        GEOM_CYLINDER => lathe(&[[0.0, -s[1]], [s[0], -s[1]], [s[0], s[1]], [0.0, s[1]]]),
        GEOM_SPHERE => lathe(&capsule_profile(s[0], 0.0)),
        k => unreachable!("geom kind {k} has no tessellation"),
    };
    let q = crate::model::pose::quat(g.quat).as_dquat();
    let p = DVec3::new(g.pos[0].into(), g.pos[1].into(), g.pos[2].into());
    local.iter().map(|t| t.map(|v| p + q * v)).collect()
}

/// (radius, z) from the bottom pole to the top pole of a capsule (half_length 0: a sphere).
fn capsule_profile(r: f64, h: f64) -> Vec<[f64; 2]> {
    let angle = |i: usize| std::f64::consts::FRAC_PI_2 * i as f64 / RINGS as f64;
    let mut p: Vec<[f64; 2]> = (0..RINGS).map(|i| [r * angle(i).sin(), -h - r * angle(i).cos()]).collect();
    p.push([r, -h]);
    if h > 0.0 {
        p.push([r, h]);
    }
    p.extend((0..RINGS).rev().map(|i| [r * angle(i).sin(), h + r * angle(i).cos()]));
    p
}

/// The surface of revolution about z of a profile (radius, z) that runs upwards; bands touching the
/// axis become fans.
fn lathe(profile: &[[f64; 2]]) -> Vec<[V3; 3]> {
    let ring = |[r, z]: [f64; 2], i: usize| {
        let a = std::f64::consts::TAU * (i % SEGMENTS) as f64 / SEGMENTS as f64;
        DVec3::new(r * a.cos(), r * a.sin(), z)
    };
    let mut out = Vec::new();
    for w in profile.windows(2) {
        for i in 0..SEGMENTS {
            let (a, b, c, d) = (ring(w[0], i), ring(w[0], i + 1), ring(w[1], i + 1), ring(w[1], i));
            if w[0][0] > 0.0 {
                out.push([a, b, c]);
            }
            if w[1][0] > 0.0 {
                out.push([a, c, d]);
            }
        }
    }
    out
}

fn box_triangles(h: V3) -> Vec<[V3; 3]> {
    let mut out = Vec::new();
    // Each face: its axis k, side s; u, v span it with u x v = s e_k.
    for k in 0..3 {
        for s in [-1.0, 1.0] {
            let (u, v) = ((k + 1) % 3, (k + 2) % 3);
            let corner = |a: f64, b: f64| {
                let mut p = DVec3::ZERO;
                p[k] = s * h[k];
                p[u] = a * h[u];
                p[v] = b * s * h[v];
                p
            };
            let (p0, p1, p2, p3) = (corner(-1.0, -1.0), corner(1.0, -1.0), corner(1.0, 1.0), corner(-1.0, 1.0));
            out.push([p0, p1, p2]);
            out.push([p0, p2, p3]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every face of a convex primitive points away from its centre and none is degenerate; the mesh
    /// is closed and consistently wound: every directed edge meets its reverse exactly once.
    fn check_closed_outward(tris: &[[V3; 3]], centre: V3) {
        let key = |v: V3| v.to_array().map(|x| (x * 1e9).round() as i64);
        let mut edges = std::collections::HashMap::new();
        for &[a, b, c] in tris {
            let n = (b - a).cross(c - a);
            assert!(n.length_squared() > 1e-14, "degenerate triangle {a:?} {b:?} {c:?}");
            assert!(n.dot((a + b + c) / 3.0 - centre) > 0.0, "inward face {a:?} {b:?} {c:?}");
            for (p, q) in [(a, b), (b, c), (c, a)] {
                *edges.entry((key(p), key(q))).or_insert(0) += 1;
            }
        }
        for (&(p, q), &count) in &edges {
            assert_eq!((count, edges.get(&(q, p))), (1, Some(&1)), "edge {p:?} -> {q:?}");
        }
    }

    #[test]
    fn primitives_are_closed_and_face_outwards() {
        check_closed_outward(&box_triangles(DVec3::new(0.04, 0.015, 0.03)), DVec3::ZERO);
        check_closed_outward(&lathe(&[[0.0, -0.05], [0.07, -0.05], [0.07, 0.05], [0.0, 0.05]]), DVec3::ZERO);
        let capsule = lathe(&capsule_profile(0.06, 0.1));
        check_closed_outward(&capsule, DVec3::ZERO);
        // Two pole fans and 2 RINGS - 1 bands of quads.
        assert_eq!(capsule.len(), 4 * SEGMENTS * RINGS);
        check_closed_outward(&lathe(&capsule_profile(0.05, 0.0)), DVec3::ZERO);
    }

    #[test]
    fn scene_has_every_visual_geom_and_the_box() {
        let model = crate::model::Model::load(&crate::config::Config::default()).unwrap();
        let tris = scene(&model, [0.04, 0.015, 0.03], [1.0, 0.0, 0.0]);
        let bodies: std::collections::BTreeSet<u32> = tris.iter().map(|t| t.body).collect();
        let visual: std::collections::BTreeSet<u32> = model.geoms.iter().filter(|g| g.flags & GEOM_VISUAL != 0).map(|g| g.body).collect();
        assert_eq!(bodies, visual.into_iter().chain([model.n_body() as u32]).collect());
        assert_eq!(tris.iter().filter(|t| t.body == model.n_body() as u32).count(), 12);
        assert!(tris.len() < 1000, "{} triangles", tris.len());
    }
}
