//! URDF -> RobotDesc with urdf-rs. Every error names the file and the element at fault.

use super::{BodyDesc, GeomDesc, JointDesc, JointKind, RobotDesc, Shape};
use anyhow::{Context, Result, bail};
use glam::{DMat3, DQuat, DVec3, EulerRot};
use std::path::Path;

const DEFAULT_RGBA: [f32; 4] = [0.8, 0.8, 0.8, 1.0];

/// The URDF at `path`, or the built-in Panda.
pub fn load(path: Option<&Path>) -> Result<RobotDesc> {
    let (text, file) = match path {
        Some(p) => (std::fs::read_to_string(p).with_context(|| format!("cannot read URDF {}", p.display()))?, p.display().to_string()),
        None => (crate::config::BUILT_IN_URDF.to_string(), "(built-in Franka Panda)".to_string()),
    };
    let robot = urdf_rs::read_from_string(&text).map_err(|e| anyhow::anyhow!("malformed URDF {file}: {e}"))?;
    from_urdf(&robot).with_context(|| format!("URDF {file}"))
}

fn from_urdf(robot: &urdf_rs::Robot) -> Result<RobotDesc> {
    let link = |name: &str| robot.links.iter().position(|l| l.name == name);
    for j in &robot.joints {
        for (role, name) in [("parent", &j.parent.link), ("child", &j.child.link)] {
            if link(name).is_none() {
                bail!("joint '{}': {role} link '{name}' does not exist", j.name);
            }
        }
    }
    let roots: Vec<&str> =
        robot.links.iter().filter(|l| !robot.joints.iter().any(|j| j.child.link == l.name)).map(|l| l.name.as_str()).collect();
    let [root] = roots[..] else {
        bail!("expected one root link (a link that is no joint's child), found {}: {roots:?}", roots.len());
    };

    // Depth-first from the root, children in file order: parents always precede children.
    let mut bodies: Vec<BodyDesc> = Vec::new();
    let mut stack: Vec<(&str, Option<usize>, Option<&urdf_rs::Joint>)> = vec![(root, None, None)];
    while let Some((name, parent, joint)) = stack.pop() {
        if bodies.iter().any(|b| b.name == name) {
            bail!("link '{name}' is reached twice: the joints do not form a tree");
        }
        let l = &robot.links[link(name).unwrap()];
        let (pos, quat, joint) = match joint {
            None => ([0.0; 3], [1.0, 0.0, 0.0, 0.0], None),
            Some(j) => (j.origin.xyz.0, quat_from_rpy(j.origin.rpy.0), convert_joint(j)?),
        };
        let inertial = &l.inertial;
        let inertia = [
            inertial.inertia.ixx,
            inertial.inertia.iyy,
            inertial.inertia.izz,
            inertial.inertia.ixy,
            inertial.inertia.ixz,
            inertial.inertia.iyz,
        ];
        let geom = |origin: &urdf_rs::Pose, g: &urdf_rs::Geometry, rgba: [f32; 4], what: &str| -> Result<GeomDesc> {
            Ok(GeomDesc {
                shape: convert_shape(g).with_context(|| format!("link '{name}', {what}"))?,
                pos: origin.xyz.0,
                quat: quat_from_rpy(origin.rpy.0),
                rgba,
            })
        };
        let collision = l.collision.iter().map(|c| geom(&c.origin, &c.geometry, DEFAULT_RGBA, "collision")).collect::<Result<_>>()?;
        let visual = l
            .visual
            .iter()
            .map(|v| geom(&v.origin, &v.geometry, material_rgba(robot, v.material.as_ref()), "visual"))
            .collect::<Result<_>>()?;
        let index = bodies.len();
        bodies.push(BodyDesc {
            name: name.to_string(),
            parent,
            pos,
            quat,
            joint,
            mass: inertial.mass.value,
            com: inertial.origin.xyz.0,
            inertia: rotate_inertia(inertial.origin.rpy.0, inertia),
            collision,
            visual,
        });
        for j in robot.joints.iter().rev().filter(|j| j.parent.link == name) {
            stack.push((&j.child.link, Some(index), Some(j)));
        }
    }
    Ok(RobotDesc { name: robot.name.clone(), bodies })
}

fn convert_joint(j: &urdf_rs::Joint) -> Result<Option<JointDesc>> {
    use urdf_rs::JointType as T;
    let (kind, range) = match j.joint_type {
        T::Fixed => return Ok(None),
        T::Revolute => (JointKind::Hinge, Some([j.limit.lower, j.limit.upper])),
        T::Continuous => (JointKind::Hinge, None),
        T::Prismatic => (JointKind::Slide, Some([j.limit.lower, j.limit.upper])),
        ref other => bail!("joint '{}' has type {other:?}; supported: revolute, continuous, prismatic, fixed", j.name),
    };
    if let Some([lo, hi]) = range
        && !(lo <= hi)
    {
        bail!("joint '{}': limit lower {lo} is above upper {hi}", j.name);
    }
    let a = j.axis.xyz.0;
    let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    if !(n > 1e-9) {
        bail!("joint '{}': axis {a:?} has no direction", j.name);
    }
    Ok(Some(JointDesc { name: j.name.clone(), kind, axis: a.map(|x| x / n), range }))
}

fn convert_shape(g: &urdf_rs::Geometry) -> Result<Shape> {
    use urdf_rs::Geometry as G;
    Ok(match *g {
        G::Box { size } => Shape::Box { half: size.0.map(|s| 0.5 * s) },
        G::Capsule { radius, length } => Shape::Capsule { radius, half_length: 0.5 * length },
        G::Cylinder { radius, length } => Shape::Cylinder { radius, half_length: 0.5 * length },
        G::Sphere { radius } => Shape::Sphere { radius },
        G::Mesh { ref filename, .. } => bail!("mesh '{filename}': only box, capsule, cylinder and sphere primitives are supported"),
    })
}

/// A visual's colour: its own, else the robot-level material of that name, else light grey.
fn material_rgba(robot: &urdf_rs::Robot, m: Option<&urdf_rs::Material>) -> [f32; 4] {
    let Some(m) = m else { return DEFAULT_RGBA };
    let own = m.color.as_ref();
    let named = || robot.materials.iter().find(|r| r.name == m.name).and_then(|r| r.color.as_ref());
    own.or_else(named).map_or(DEFAULT_RGBA, |c| c.rgba.0.map(|x| x as f32))
}

/// URDF rpy (fixed axes X, then Y, then Z): q = qz(yaw) qy(pitch) qx(roll).
fn rpy_rotation([roll, pitch, yaw]: [f64; 3]) -> DQuat {
    DQuat::from_euler(EulerRot::ZYX, yaw, pitch, roll)
}

/// The rpy rotation as the model stores it: (w, x, y, z).
fn quat_from_rpy(rpy: [f64; 3]) -> [f64; 4] {
    let q = rpy_rotation(rpy);
    [q.w, q.x, q.y, q.z]
}

/// An inertia (ixx, iyy, izz, ixy, ixz, iyz) given in a frame turned by rpy, in the link's frame:
/// R I R^T, same packing.
fn rotate_inertia(rpy: [f64; 3], [ixx, iyy, izz, ixy, ixz, iyz]: [f64; 6]) -> [f64; 6] {
    let r = DMat3::from_quat(rpy_rotation(rpy));
    let o = r * DMat3::from_cols(DVec3::new(ixx, ixy, ixz), DVec3::new(ixy, iyy, iyz), DVec3::new(ixz, iyz, izz)) * r.transpose();
    [o.x_axis.x, o.y_axis.y, o.z_axis.z, o.y_axis.x, o.z_axis.x, o.z_axis.y]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_1_SQRT_2, FRAC_PI_2};

    fn close(a: &[f64], b: &[f64]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    #[test]
    fn rpy_matches_axis_rotations() {
        // roll -pi/2 is MuJoCo's quat "1 -1 0 0" (normalised)
        let q = quat_from_rpy([-FRAC_PI_2, 0.0, 0.0]);
        assert!(close(&q, &[FRAC_1_SQRT_2, -FRAC_1_SQRT_2, 0.0, 0.0]), "{q:?}");
        // pitch then yaw about the fixed axes: R = Rz Ry, so x goes to Rz (Ry x) = -z
        let v = rpy_rotation([0.0, FRAC_PI_2, FRAC_PI_2]) * DVec3::X;
        assert!(close(&v.to_array(), &[0.0, 0.0, -1.0]), "{v:?}");
    }

    #[test]
    fn inertia_rotation_about_z_swaps_axes() {
        let i = rotate_inertia([0.0, 0.0, FRAC_PI_2], [1.0, 2.0, 3.0, 0.0, 0.0, 0.0]);
        assert!(close(&i, &[2.0, 1.0, 3.0, 0.0, 0.0, 0.0]), "{i:?}");
        // a product of inertia moves with its axes: ixy about z by pi/2 flips sign
        let i = rotate_inertia([0.0, 0.0, FRAC_PI_2], [1.0, 1.0, 3.0, 0.5, 0.0, 0.0]);
        assert!(close(&i, &[1.0, 1.0, 3.0, -0.5, 0.0, 0.0]), "{i:?}");
    }
}
