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
/// least squares step on the scaled action within the joint ranges (the twin's `dls_within`), the
/// targets.
pub(super) fn step_shader(model: &Model) -> Generated {
    tree::stage("ik", model, |o| {
        tree::fk(o, model);
        let h = model.hand;
        let cols = tree::jacobian(o, model, h, &format!("xp{h}"));
        for a in 0..6 {
            wgsl!(o, "let dx{a} = action[env * 6u + {a}u] * opt.action_scale;");
        }
        for i in 0..model.nv {
            wgsl!(o, "var dq{i} = 0.0;");
        }
        let dx: [String; 6] = std::array::from_fn(|a| format!("dx{a}"));
        dls(o, &cols, |i| (format!("jl{i}"), format!("ja{i}")), &dx);
        // A dof whose target leaves its range stops at the bound (m{i} = 0, t{i} the step it can still
        // take); the hand motion left over goes to the others, solved again without its column.
        wgsl!(o, "var rl = vec3<f32>(dx0, dx1, dx2);\n    var ra = vec3<f32>(dx3, dx4, dx5);");
        let limited: Vec<usize> = cols.iter().copied().filter(|&i| model.dofs[i].range[0] <= model.dofs[i].range[1]).collect();
        for &i in &limited {
            let [lo, hi] = model.dofs[i].range;
            wgsl!(o, "let t{i} = clamp(q{i} + dq{i}, {lo:?}, {hi:?}) - q{i};");
            wgsl!(o, "let m{i} = select(1.0, 0.0, opt.ranges != 0u && (q{i} + dq{i} < {lo:?} || q{i} + dq{i} > {hi:?}));");
            wgsl!(o, "rl -= jl{i} * ((1.0 - m{i}) * t{i});\n    ra -= ja{i} * ((1.0 - m{i}) * t{i});");
        }
        let rest = ["rl.x", "rl.y", "rl.z", "ra.x", "ra.y", "ra.z"].map(String::from);
        let masked = |i: usize| match limited.contains(&i) {
            true => (format!("(jl{i} * m{i})"), format!("(ja{i} * m{i})")),
            false => (format!("jl{i}"), format!("ja{i}")),
        };
        dls(o, &cols, masked, &rest);
        for &i in &limited {
            wgsl!(o, "dq{i} += (1.0 - m{i}) * t{i};");
        }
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
        for i in 0..nv {
            wgsl!(o, "var dq{i} = 0.0;");
        }
        dls(o, &cols, |i| (format!("jl{i}"), format!("ja{i}")), &["sp.x", "sp.y", "sp.z", "sr.x", "sr.y", "sr.z"].map(String::from));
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

/// dls (twin: src/twin/ik.rs) written out as one block, after `tree::jacobian` wrote the columns
/// `cols`: `col(i)` gives column i's linear and angular parts (expressions), `dx` the hand motion;
/// assigns dq{i} (declared by the caller) for every dof in cols. J J^T in 3x3 blocks
/// [[ll, la], [la^T, aa]], plus lambda^2 on the diagonal, as the 6 x 6 lower triangle a{r}_{c}.
fn dls(o: &mut String, cols: &[usize], col: impl Fn(usize) -> (String, String), dx: &[String; 6]) {
    wgsl!(o, "{{");
    for (a, e) in dx.iter().enumerate() {
        wgsl!(o, "var x{a} = {e};");
    }
    wgsl!(o, "var ll = mat3x3<f32>();\n    var la = mat3x3<f32>();\n    var aa = mat3x3<f32>();");
    for &i in cols {
        let (l, a) = col(i);
        wgsl!(o, "ll += outer({l}, {l});\n    la += outer({l}, {a});\n    aa += outer({a}, {a});");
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
    for &i in cols {
        let (l, a) = col(i);
        wgsl!(o, "dq{i} = dot({l}, yl) + dot({a}, ya);");
    }
    wgsl!(o, "}}");
}
