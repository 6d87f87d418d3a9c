//! Dispatchers of shaders/ik.wgsl and shaders/ik_solve.wgsl (twin: src/twin/ik.rs), and the two
//! stages' entry points, written for the model's tree (src/sim/tree.rs says why).

use super::tree::{self, wgsl};
use super::{Sim, State};
use crate::gpu::Generated;
use crate::model::Model;
use cubecl::server::Handle;

impl Sim {
    /// The action IK: `action` (n_env, 6) -> `s.ctrl` (one damped-least-squares step, fingers to the
    /// gripper target), for all environments.
    pub fn ik_step(&self, s: &State, action: &Handle) {
        self.gpu.launch_generated(
            &self.ik_shader,
            s.n_env as u32,
            &[&s.dims_hand, &self.bodies, &self.ik_opt_buf, &s.qpos, action, &s.ctrl],
        );
    }

    /// The full IK from the current qpos to the hand poses in `s.ik_goal`: writes `s.ik_solution`,
    /// `s.ik_converged`, and as PD targets `s.ctrl` (the solution, fingers open).
    pub fn ik_solve(&self, s: &State) {
        self.reach(s, false);
    }

    /// The scripted phases' step (the grasp-and-lift routine, evaluation): PD targets `s.ctrl` that put
    /// the hand at `s.ik_goal`, by the full IK from the current qpos, with the gripper open
    /// (control.gripper_open) or closed (control.gripper_closed). Follow with `physics`.
    pub fn reach(&self, s: &State, closed: bool) {
        let opt = if closed { &self.ik_closed_buf } else { &self.ik_opt_buf };
        self.gpu.launch_generated(
            &self.ik_solve_shader,
            s.n_env as u32,
            &[&s.dims_hand, &self.bodies, opt, &s.qpos, &self.dofs, &s.ik_goal, &s.ik_solution, &s.ik_converged, &s.ctrl],
        );
    }
}

/// shaders/ik.wgsl completed with its entry point for `model`: fk, the hand Jacobian, one damped
/// least squares step on the scaled action, the targets.
pub(super) fn step_shader(model: &Model) -> Generated {
    tree::stage("ik", model, |o| {
        tree::fk(o, model);
        let h = model.hand;
        let cols = tree::jacobian(o, model, h, &format!("xp{h}"));
        for a in 0..6 {
            wgsl!(o, "var x{a} = action[env * 6u + {a}u] * opt.action_scale;");
        }
        dls(o, model.nv, &cols);
        for i in 0..model.nv {
            wgsl!(o, "ctrl[env * {}u + {i}u] = select(q{i} + dq{i}, opt.gripper, {i}u == opt.finger0 || {i}u == opt.finger1);", model.nv);
        }
    })
}

/// shaders/ik_solve.wgsl completed with its entry point for `model`: damped least squares steps
/// toward the goal, each with fk and the hand Jacobian at the joint positions q{i} it updates.
pub(super) fn solve_shader(model: &Model) -> Generated {
    tree::stage("ik_solve", model, |o| {
        let (h, nv) = (model.hand, model.nv);
        wgsl!(o, "let o = env * 7u;\n    let tp = vec3<f32>(goal[o], goal[o + 1u], goal[o + 2u]);");
        wgsl!(o, "let tq = quat_normalize(vec4<f32>(goal[o + 3u], goal[o + 4u], goal[o + 5u], goal[o + 6u]));");
        wgsl!(o, "var ok = 0.0;\n    for (var it = 0u; it <= opt.max_iter; it++) {{");
        tree::fk(o, model);
        wgsl!(o, "let hp = xp{h};\n    let ep = tp - hp;\n    let er = rotation_error(tq, xr{h});");
        wgsl!(o, "if length(ep) < opt.pos_tol && length(er) < opt.rot_tol {{\n        ok = 1.0;\n        break;\n    }}");
        wgsl!(o, "if it == opt.max_iter {{\n        break;\n    }}");
        let cols = tree::jacobian(o, model, h, "hp");
        wgsl!(o, "let sp = clamp_len(ep, MAX_STEP_POS);\n    let sr = clamp_len(er, MAX_STEP_ROT);");
        for (a, e) in ["sp.x", "sp.y", "sp.z", "sr.x", "sr.y", "sr.z"].iter().enumerate() {
            wgsl!(o, "var x{a} = {e};");
        }
        dls(o, nv, &cols);
        for i in 0..nv {
            wgsl!(
                o,
                "let rg{i} = dofs[{i}].range;\n    q{i} = select(q{i} + dq{i}, clamp(q{i} + dq{i}, rg{i}.x, rg{i}.y), rg{i}.x <= rg{i}.y);"
            );
        }
        wgsl!(o, "}}");
        for i in 0..nv {
            wgsl!(o, "solution[env * {}u + {i}u] = q{i};", model.nq);
            wgsl!(o, "ctrl[env * {nv}u + {i}u] = select(q{i}, opt.gripper, {i}u == opt.finger0 || {i}u == opt.finger1);");
        }
        wgsl!(o, "converged[env] = ok;");
    })
}

/// dls (twin: src/twin/ik.rs) written out, after `tree::jacobian` wrote the columns `cols` and with
/// the hand motion in x0..x5: dq{i} for every dof. J J^T in 3x3 blocks [[ll, la], [la^T, aa]], plus
/// lambda^2 on the diagonal, as the 6 x 6 lower triangle a{r}_{c}.
fn dls(o: &mut String, nv: usize, cols: &[usize]) {
    wgsl!(o, "var ll = mat3x3<f32>();\n    var la = mat3x3<f32>();\n    var aa = mat3x3<f32>();");
    for i in cols {
        wgsl!(o, "ll += outer(jl{i}, jl{i});\n    la += outer(jl{i}, ja{i});\n    aa += outer(ja{i}, ja{i});");
    }
    wgsl!(o, "let l2 = opt.damping * opt.damping;");
    for r in 0..6 {
        for c in 0..=r {
            let block = match (r < 3, c < 3) {
                (true, _) => format!("ll[{c}][{r}]"),
                (false, true) => format!("la[{}][{c}]", r - 3),
                (false, false) => format!("aa[{}][{}]", c - 3, r - 3),
            };
            wgsl!(o, "var a{r}_{c} = {block}{};", if r == c { " + l2" } else { "" });
        }
    }
    tree::cholesky(o, 6);
    tree::chol_solve(o, 6);
    wgsl!(o, "let yl = vec3<f32>(x0, x1, x2);\n    let ya = vec3<f32>(x3, x4, x5);");
    for i in 0..nv {
        match cols.contains(&i) {
            true => wgsl!(o, "let dq{i} = dot(jl{i}, yl) + dot(ja{i}, ya);"),
            false => wgsl!(o, "let dq{i} = 0.0;"),
        }
    }
}
