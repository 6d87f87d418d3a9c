//! Dispatcher of shaders/dynamics.wgsl (twin: src/twin/dynamics.rs), and the stage's entry point,
//! written for the model's tree (src/sim/tree.rs says why). On lavapipe the written-out stage ran
//! 3.2x as fast as the generic walks (10.9 -> 3.4 ms a call at 2048 environments).

use super::tree::{self, wgsl};
use super::{Sim, State};
use crate::gpu::Generated;
use crate::layout::model::{JNT_FIXED, JNT_HINGE};
use crate::model::Model;

impl Sim {
    /// The smooth dynamics of one substep of all environments: qm, qfrc_bias at the current state,
    /// and qvel_smooth, qld for `solve` (the state itself is left as it is).
    pub fn dynamics(&self, s: &State) {
        self.gpu.launch_generated(
            &self.dynamics_shader,
            s.n_env as u32,
            &[&s.dims, &self.bodies, &self.dofs, &self.opt_buf, &s.qpos, &s.qvel, &s.ctrl, &s.qm, &s.qfrc_bias, &s.qvel_smooth, &s.qld],
        );
    }
}

/// shaders/dynamics.wgsl completed with its entry point for `model`.
pub(super) fn shader(model: &Model) -> Generated {
    tree::stage("dynamics", model, |o| entry_point(o, model))
}

/// The body of dynamics.wgsl's `fn main` for this tree, after q{i} (tree::stage). Names: per body b,
/// xp{b} / xr{b} (world pose), ax{b} (joint axis, world), sw{b} / sv{b} (its motion per unit qdot),
/// m{b}, c{b}, in{b} (mass, centre of mass, inertia in world axes), cmass / cmc / cio{b} (its
/// subtree's), w / wd / acc / fb / nb{b} (Newton-Euler); per dof i: qd{i}, bias{i}, x{i} (right-hand
/// side, then solution); a{i}_{j}, i >= j: the lower triangle of M, then of its factor.
fn entry_point(o: &mut String, model: &Model) {
    let bodies = &model.bodies;
    let (nb, nv) = (bodies.len(), model.nv);
    let parent = |b: usize| usize::try_from(bodies[b].parent).ok();
    let dof = |b: usize| (bodies[b].jnt_type != JNT_FIXED).then_some(bodies[b].dof_adr as usize);
    macro_rules! w {
        ($($t:tt)*) => { wgsl!(o, $($t)*) };
    }
    w!("let h = opt.timestep;");
    for i in 0..nv {
        w!("let qd{i} = qvel[env * {nv}u + {i}u];");
    }

    // Kinematics and each joint's motion.
    tree::fk(o, model);
    for b in 0..nb {
        match bodies[b].jnt_type {
            JNT_FIXED => {}
            JNT_HINGE => {
                w!("let ax{b} = quat_rotate(xr{b}, bodies[{b}].axis.xyz);\n    let sw{b} = ax{b};\n    let sv{b} = cross(xp{b}, ax{b});")
            }
            _ => w!("let ax{b} = quat_rotate(xr{b}, bodies[{b}].axis.xyz);\n    let sw{b} = vec3<f32>(0.0);\n    let sv{b} = ax{b};"),
        }
    }

    // Mass matrix: subtree inertias, then M[i][j] for every dof j on the path from dof i to the root.
    for b in 0..nb {
        w!("let m{b} = bodies[{b}].com_mass.w;");
        w!("let c{b} = xp{b} + quat_rotate(xr{b}, bodies[{b}].com_mass.xyz);");
        w!("let in{b} = body_inertia({b}u, xr{b});");
        w!("var cmass{b} = m{b};\n    var cmc{b} = m{b} * c{b};");
        w!("var cio{b} = in{b} + (IDENTITY * dot(c{b}, c{b}) - mat3x3<f32>(c{b} * c{b}.x, c{b} * c{b}.y, c{b} * c{b}.z)) * m{b};");
    }
    for b in (0..nb).rev() {
        if let Some(p) = parent(b) {
            w!("cmass{p} += cmass{b};\n    cmc{p} += cmc{b};\n    cio{p} += cio{b};");
        }
    }
    let mut on_path = vec![false; nv * nv];
    for b in 0..nb {
        let Some(i) = dof(b) else { continue };
        w!("let l{b} = cio{b} * sw{b} + cross(cmc{b}, sv{b});\n    let pm{b} = cmass{b} * sv{b} + cross(sw{b}, cmc{b});");
        let mut k = Some(b);
        while let Some(kb) = k {
            if let Some(j) = dof(kb) {
                w!("var a{i}_{j} = dot(sw{kb}, l{b}) + dot(sv{kb}, pm{b});");
                on_path[i * nv + j] = true;
            }
            k = parent(kb);
        }
    }
    for i in 0..nv {
        for j in 0..i {
            if !on_path[i * nv + j] {
                w!("var a{i}_{j} = 0.0;");
            }
        }
        w!("a{i}_{i} += dofs[{i}].armature;");
    }
    // qm whole; qld's upper triangle keeps M, as a factorisation in place leaves it.
    let lower = |i: usize, j: usize| if i >= j { format!("a{i}_{j}") } else { format!("a{j}_{i}") };
    for i in 0..nv {
        for j in 0..nv {
            w!("qm[env * {}u + {}u] = {};", nv * nv, i * nv + j, lower(i, j));
            if j > i {
                w!("qld[env * {}u + {}u] = {};", nv * nv, i * nv + j, lower(i, j));
            }
        }
    }

    // Bias forces by recursive Newton-Euler at qacc = 0: velocities and accelerations out from the
    // root, then forces back in.
    for b in 0..nb {
        let (wp, wdp, ap, op) = match parent(b) {
            None => ("vec3<f32>(0.0)".into(), "vec3<f32>(0.0)".into(), "-opt.gravity".into(), "vec3<f32>(0.0)".into()),
            Some(p) => (format!("w{p}"), format!("wd{p}"), format!("acc{p}"), format!("xp{p}")),
        };
        w!("let d{b} = xp{b} - {op};");
        let acc = format!("{ap} + cross({wdp}, d{b}) + cross({wp}, cross({wp}, d{b}))");
        match (bodies[b].jnt_type, dof(b)) {
            (JNT_HINGE, Some(i)) => {
                w!("let s{b} = ax{b} * qd{i};\n    let w{b} = {wp} + s{b};\n    let wd{b} = {wdp} + cross({wp}, s{b});");
                w!("let acc{b} = {acc};");
            }
            (_, Some(i)) => {
                w!("let s{b} = ax{b} * qd{i};\n    let w{b} = {wp};\n    let wd{b} = {wdp};");
                w!("let acc{b} = {acc} + 2.0 * cross({wp}, s{b});");
            }
            (_, None) => w!("let w{b} = {wp};\n    let wd{b} = {wdp};\n    let acc{b} = {acc};"),
        }
        w!("let rc{b} = quat_rotate(xr{b}, bodies[{b}].com_mass.xyz);");
        w!("let f{b} = m{b} * (acc{b} + cross(wd{b}, rc{b}) + cross(w{b}, cross(w{b}, rc{b})));");
        w!("var fb{b} = f{b};\n    var nb{b} = in{b} * wd{b} + cross(w{b}, in{b} * w{b}) + cross(rc{b}, f{b});");
    }
    for b in (0..nb).rev() {
        if let Some(i) = dof(b) {
            w!("let bias{i} = dot(ax{b}, {}{b});", if bodies[b].jnt_type == JNT_HINGE { "nb" } else { "fb" });
        }
        if let Some(p) = parent(b) {
            w!("fb{p} += fb{b};\n    nb{p} += nb{b} + cross(xp{b} - xp{p}, fb{b});");
        }
    }

    // Actuators and the implicit velocity terms (actuate() in the static part).
    for i in 0..nv {
        w!("qfrc_bias[env * {nv}u + {i}u] = bias{i};");
        w!("let u{i} = actuate({i}u, ctrl[env * {nv}u + {i}u], q{i}, qd{i}, bias{i});");
        w!("var x{i} = u{i}.x;\n    a{i}_{i} += h * u{i}.y;");
    }

    // Cholesky factor in place, qld's lower triangle, then the solve.
    tree::cholesky(o, nv);
    for i in 0..nv {
        for j in 0..=i {
            w!("qld[env * {}u + {}u] = a{i}_{j};", nv * nv, i * nv + j);
        }
    }
    tree::chol_solve(o, nv);
    for i in 0..nv {
        w!("qvel_smooth[env * {nv}u + {i}u] = qd{i} + h * x{i};");
    }
}
