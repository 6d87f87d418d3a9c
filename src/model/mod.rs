//! The robot: URDF -> [`RobotDesc`] (a tree in f64, as written) -> [`Model`] (flat f32 arrays for the
//! GPU, MuJoCo's naming: body, dof, geom, qpos, qvel). Bodies are in tree order: parents first.

pub mod pose;
mod urdf;

use crate::config::Config;
use crate::layout::model as layout;
use anyhow::{Context, Result, bail};
use bytemuck::Zeroable;

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JointKind {
    Hinge,
    Slide,
}

#[derive(Debug, Clone, PartialEq)]
pub struct JointDesc {
    pub name: String,
    pub kind: JointKind,
    /// Unit axis in the child body's frame.
    pub axis: [f64; 3],
    /// Limits (rad or m); `None` for a continuous joint.
    pub range: Option<[f64; 2]>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    Box {
        half: [f64; 3],
    },
    /// Segment along local z of length 2 * half_length, swept by a sphere of `radius`.
    Capsule {
        radius: f64,
        half_length: f64,
    },
    Cylinder {
        radius: f64,
        half_length: f64,
    },
    Sphere {
        radius: f64,
    },
}

#[derive(Debug, Clone, PartialEq)]
pub struct GeomDesc {
    pub shape: Shape,
    pub pos: [f64; 3],
    pub quat: [f64; 4],
    pub rgba: [f32; 4],
}

#[derive(Debug, Clone, PartialEq)]
pub struct BodyDesc {
    pub name: String,
    pub parent: Option<usize>,
    /// Frame at q = 0 relative to the parent's frame.
    pub pos: [f64; 3],
    pub quat: [f64; 4],
    /// The joint that moves this body relative to its parent; `None` = welded.
    pub joint: Option<JointDesc>,
    pub mass: f64,
    /// Centre of mass in the body frame.
    pub com: [f64; 3],
    /// Inertia about the centre of mass in body axes: ixx, iyy, izz, ixy, ixz, iyz.
    pub inertia: [f64; 6],
    pub collision: Vec<GeomDesc>,
    pub visual: Vec<GeomDesc>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct RobotDesc {
    pub name: String,
    pub bodies: Vec<BodyDesc>,
}

impl RobotDesc {
    pub fn body(&self, name: &str) -> Option<usize> {
        self.bodies.iter().position(|b| b.name == name)
    }
}

/// The flat model every environment shares. `nq == nv` while all joints are hinges and slides.
#[derive(Debug, Clone)]
pub struct Model {
    pub desc: RobotDesc,
    /// (n_body) in tree order.
    pub bodies: Vec<layout::Body>,
    /// (nv) limits, armature, damping.
    pub dofs: Vec<layout::Dof>,
    /// (n_geom) collision and visual primitives.
    pub geoms: Vec<layout::Geom>,
    pub nq: usize,
    pub nv: usize,
    /// Body indices of the links the task uses.
    pub hand: usize,
    pub left_finger: usize,
    pub right_finger: usize,
}

impl Model {
    /// Loads the URDF named by the config and flattens it with the config's joint and PD numbers.
    pub fn load(cfg: &Config) -> Result<Self> {
        let load = || {
            let path = cfg.robot.urdf.as_deref();
            let desc = urdf::load(path).context("cannot load the robot")?;
            Self::from_desc(desc, cfg).with_context(|| format!("robot {}", path.map_or("(built-in)".into(), |p| p.display().to_string())))
        };
        load().map_err(crate::config::InputError::wrap)
    }

    pub fn from_desc(desc: RobotDesc, config: &Config) -> Result<Self> {
        let (cfg, ctl) = (&config.robot, &config.control);
        if desc.bodies.len() > layout::MAX_BODY {
            bail!("{} links, more than the {} the kernels handle", desc.bodies.len(), layout::MAX_BODY);
        }
        let find = |name: &str, key: &str| {
            desc.body(name).with_context(|| format!("link '{name}' (robot.{key} in the config) not found in the URDF"))
        };
        let (hand, left_finger, right_finger) =
            (find(&cfg.hand, "hand")?, find(&cfg.left_finger, "left_finger")?, find(&cfg.right_finger, "right_finger")?);

        let v3 = |v: [f64; 3], w: f64| [v[0] as f32, v[1] as f32, v[2] as f32, w as f32];
        let v4 = |q: [f64; 4]| q.map(|x| x as f32);
        let (mut bodies, mut dofs, mut geoms) = (Vec::new(), Vec::new(), Vec::new());
        for (i, b) in desc.bodies.iter().enumerate() {
            let (jnt_type, axis, adr) = match &b.joint {
                None => (layout::JNT_FIXED, [0.0; 3], 0),
                Some(j) => {
                    let range = j.range.map_or([1.0, -1.0], |r| [r[0] as f32, r[1] as f32]);
                    let d = dofs.len();
                    if d >= ctl.kp.len() {
                        bail!("joint '{}' is dof {d}, but control.kp/kv/force_limit have {} entries", j.name, ctl.kp.len());
                    }
                    dofs.push(layout::Dof {
                        range,
                        armature: cfg.armature,
                        damping: cfg.damping,
                        kp: ctl.kp[d],
                        kv: ctl.kv[d],
                        force_limit: ctl.force_limit[d],
                        pad0: 0.0,
                    });
                    let kind = match j.kind {
                        JointKind::Hinge => layout::JNT_HINGE,
                        JointKind::Slide => layout::JNT_SLIDE,
                    };
                    (kind, j.axis, dofs.len() as u32 - 1)
                }
            };
            let [ixx, iyy, izz, ixy, ixz, iyz] = b.inertia;
            bodies.push(layout::Body {
                pos: v3(b.pos, 0.0),
                quat: v4(b.quat),
                axis: v3(axis, 0.0),
                com_mass: v3(b.com, b.mass),
                inertia: v3([ixx, iyy, izz], 0.0),
                inertia_off: v3([ixy, ixz, iyz], 0.0),
                parent: b.parent.map_or(-1, |p| p as i32),
                jnt_type,
                qpos_adr: adr,
                dof_adr: adr,
            });
            for (list, flags) in [(&b.collision, layout::GEOM_COLLIDE), (&b.visual, layout::GEOM_VISUAL)] {
                for g in list {
                    let (kind, size) = match g.shape {
                        Shape::Box { half } => (layout::GEOM_BOX, half),
                        Shape::Capsule { radius, half_length } => (layout::GEOM_CAPSULE, [radius, half_length, 0.0]),
                        Shape::Cylinder { radius, half_length } => (layout::GEOM_CYLINDER, [radius, half_length, 0.0]),
                        Shape::Sphere { radius } => (layout::GEOM_SPHERE, [radius, 0.0, 0.0]),
                    };
                    geoms.push(layout::Geom {
                        pos: v3(g.pos, 0.0),
                        quat: v4(g.quat),
                        size: v3(size, 0.0),
                        rgba: g.rgba,
                        body: i as u32,
                        kind,
                        flags,
                        pad0: 0,
                    });
                }
            }
        }
        let nv = dofs.len();
        if nv > layout::MAX_DOF || nv != ctl.kp.len() {
            bail!(
                "{nv} dofs: the kernels handle up to {} and control.kp/kv/force_limit must have one entry each ({} given)",
                layout::MAX_DOF,
                ctl.kp.len()
            );
        }
        Ok(Self { desc, bodies, dofs, geoms, nq: nv, nv, hand, left_finger, right_finger })
    }

    pub fn n_body(&self) -> usize {
        self.bodies.len()
    }

    /// Whether body b or one of its ancestors has a joint.
    pub fn moves(&self, b: usize) -> bool {
        let mut k = b as i32;
        while k >= 0 {
            if self.bodies[k as usize].jnt_type != layout::JNT_FIXED {
                return true;
            }
            k = self.bodies[k as usize].parent;
        }
        false
    }

    /// The centre of a finger's tip pad in that finger's frame (m): its collision geom farthest out
    /// along the finger (largest z), or the finger's origin if it has none.
    pub fn fingertip(&self, finger: usize) -> [f32; 3] {
        self.geoms
            .iter()
            .filter(|g| g.body as usize == finger && g.flags & layout::GEOM_COLLIDE != 0)
            .map(|g| [g.pos[0], g.pos[1], g.pos[2]])
            .max_by(|a, b| a[2].total_cmp(&b[2]))
            .unwrap_or([0.0; 3])
    }

    /// The collision geoms that take part in contacts: those of bodies that move (the base's would
    /// only ever meet the ground it stands on). Never empty: a robot without any gets one inert
    /// geom (flags 0), since a GPU buffer cannot be empty.
    pub fn moving_collision_geoms(&self) -> Vec<layout::Geom> {
        let geoms: Vec<layout::Geom> =
            self.geoms.iter().filter(|g| g.flags & layout::GEOM_COLLIDE != 0 && self.moves(g.body as usize)).copied().collect();
        if geoms.is_empty() { vec![layout::Geom::zeroed()] } else { geoms }
    }
}
