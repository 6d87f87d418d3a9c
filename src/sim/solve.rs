//! Dispatcher of shaders/solve.wgsl (twin: src/twin/solve.rs), and the stage's entry point, written
//! for the model's tree and MAX_CON contact slots (src/sim/tree.rs says why).
//!
//! The generic solver kept every row's J and M^-1 J^T in a scratch buffer and walked them with
//! indices that differ per thread: on lavapipe each access was a gather or a scalarised scatter over
//! the SIMD lanes, and the solve took 55 to 64 ms a call at 2048 environments where the teacher
//! works the box. Here each row is named scalars: a dof's limit row, or a contact slot's three rows
//! (normal, two tangents, as vec3 components), with the arm's dofs and the box's 6 slots literal.
//! A slot past the environment's contacts, or a dof within its range, sits behind a branch (which
//! Mesa 22.3's lavapipe runs masked, and a GPU or a later lavapipe skips where no thread takes it).

use super::tree::{self, wgsl};
use super::{Sim, State};
use crate::gpu::Generated;
use crate::layout::model::{JNT_FIXED, JNT_HINGE, MAX_CON};
use crate::model::Model;

impl Sim {
    /// Joint limits and contacts on `dynamics`' velocity, then one substep of qpos, qvel and the box.
    pub fn solve(&self, s: &State) {
        self.gpu.launch_generated(
            &self.solve_shader,
            s.n_env as u32,
            &[
                &s.dims,
                &self.bodies,
                &self.dofs,
                &self.opt_buf,
                &s.qpos,
                &s.qvel,
                &s.qvel_smooth,
                &s.qld,
                &s.boxes,
                &s.box_pose,
                &s.box_vel,
                &s.contacts,
                &s.ncon,
                &s.impulse,
            ],
        );
    }
}

/// shaders/solve.wgsl completed with its entry point for `model`.
pub(super) fn shader(model: &Model) -> Generated {
    tree::stage("solve", model, |o| entry_point(o, model))
}

/// The body of solve.wgsl's `fn main`, after q{i} (tree::stage). Names: v{k} (arm velocity), vb{k}
/// (the box's: linear, then angular); a{i}_{j}, i >= j: the factor L of M + h(D + Kv). Dof i's limit
/// row: lim{i} (active), ls{i} (its J is ls{i} on dof i), lr{i} (right-hand side), la{i} (J M^-1 J^T),
/// ll{i} (impulse), lc{i}_{k} (M^-1 J^T). Contact slot c, its normal and tangents as x, y, z:
/// cj{c}_{k} / cb{c}_{k} (J over the arm's dofs / the box's slots), cc{c}_{k} / ccb{c}_{k}
/// (M^-1 J^T), ca{c} (J M^-1 J^T, with the normal's softness cr{c}), cl{c} (impulses), crhs{c},
/// cmu{c}, ck{c} (the key).
fn entry_point(o: &mut String, model: &Model) {
    let nv = model.nv;
    assert_eq!(model.nq, nv, "the solver's tree has hinges and slides only");
    macro_rules! w {
        ($($t:tt)*) => { wgsl!(o, $($t)*) };
    }
    let list = |f: &dyn Fn(usize) -> String, n: usize, sep: &str| (0..n).map(f).collect::<Vec<_>>().join(sep);

    w!("let h = opt.timestep;\n    let bx = boxes[env];\n    let free = bx.free != 0u;");
    w!("let box_c = vec3<f32>(box_pose[env * 7u], box_pose[env * 7u + 1u], box_pose[env * 7u + 2u]);");
    w!("let box_q = vec4<f32>(box_pose[env * 7u + 3u], box_pose[env * 7u + 4u], box_pose[env * 7u + 5u], box_pose[env * 7u + 6u]);");
    for k in 0..nv {
        w!("var v{k} = qvel_smooth[env * {nv}u + {k}u];");
    }
    for k in 0..6 {
        let g = if k < 3 { format!(" + h * opt.gravity[{k}]") } else { String::new() };
        w!("var vb{k} = select(0.0, box_vel[env * 6u + {k}u]{g}, free);");
    }
    w!("let n_con = min(ncon[env], MAX_CON);");
    for i in 0..nv {
        w!("let lim{i} = leaves_range({i}u, q{i}, v{i}, h);");
    }
    w!("if n_con > 0u || {} {{", list(&|i| format!("lim{i}"), nv, " || "));
    rows(o, model);
    sweeps(o, nv);
    // A slot past the contacts kept its starting NO_KEY and zero impulses: NO_IMPULSE.
    for c in 0..MAX_CON {
        w!("impulse[env * MAX_CON + {c}u] = Impulse(ck{c}, cl{c}.x, cl{c}.y, cl{c}.z);");
    }
    w!("}} else if impulse[env * MAX_CON].key != NO_KEY {{");
    for c in 0..MAX_CON {
        w!("impulse[env * MAX_CON + {c}u] = NO_IMPULSE;");
    }
    w!("}}");
    for k in 0..nv {
        w!("qvel[env * {nv}u + {k}u] = v{k};\n    qpos[env * {nv}u + {k}u] = q{k} + h * v{k};");
    }
    w!("if free {{\n        step_box(env, bx, box_c, box_q, vec3<f32>(vb0, vb1, vb2), vec3<f32>(vb3, vb4, vb5), h);\n    }}");
}

/// The rows: each active limit, then each contact slot in use, warm-started as it is built (building
/// reads no velocity, so the velocity takes the same additions in the same order as the twin's).
fn rows(o: &mut String, model: &Model) {
    let (nv, bodies) = (model.nv, &model.bodies);
    macro_rules! w {
        ($($t:tt)*) => { wgsl!(o, $($t)*) };
    }
    for i in 0..nv {
        for j in 0..=i {
            w!("let a{i}_{j} = qld[env * {}u + {}u];", nv * nv, i * nv + j);
        }
    }
    for i in 0..nv {
        w!("var ls{i} = 0.0;\n    var lr{i} = 0.0;\n    var la{i} = 1.0;\n    var ll{i} = 0.0;");
        for k in 0..nv {
            w!("var lc{i}_{k} = 0.0;");
        }
        w!("if lim{i} {{\n    let row = limit_row({i}u, q{i}, v{i}, h);\n    ls{i} = row.x;\n    lr{i} = row.y;");
        for k in 0..nv {
            w!("var x{k} = {};", if k == i { "row.x" } else { "0.0" });
        }
        tree::chol_solve(o, nv);
        for k in 0..nv {
            w!("lc{i}_{k} = x{k};");
        }
        w!("la{i} = max(row.x * x{i}, 1e-12);\n    }}");
    }

    for c in 0..MAX_CON {
        w!("var cmu{c} = 0.0;\n    var crhs{c} = 0.0;\n    var cr{c} = 0.0;\n    var ck{c} = NO_KEY;");
        w!("var ca{c} = vec3<f32>(1.0);\n    var cl{c} = vec3<f32>(0.0);");
        for k in 0..nv {
            w!("var cj{c}_{k} = vec3<f32>(0.0);\n    var cc{c}_{k} = vec3<f32>(0.0);");
        }
        for k in 0..6 {
            w!("var cb{c}_{k} = vec3<f32>(0.0);\n    var ccb{c}_{k} = vec3<f32>(0.0);");
        }
    }
    // The joints' world axes and anchors, for the contacts' Jacobians.
    w!("if n_con > 0u {{");
    tree::fk(o, model);
    let dof_body: Vec<usize> = (0..nv)
        .map(|k| {
            (0..bodies.len()).find(|&b| bodies[b].jnt_type != JNT_FIXED && bodies[b].dof_adr as usize == k).expect("every dof has a joint")
        })
        .collect();
    for (k, &b) in dof_body.iter().enumerate() {
        w!("let ja{k} = quat_rotate(xr{b}, bodies[{b}].axis.xyz);");
    }
    // Whether body `b` is dof k's joint body or below it: the bodies whose points dof k moves.
    let moves = |k: usize| -> String {
        let below = |mut b: usize| loop {
            if b == dof_body[k] {
                return true;
            }
            match usize::try_from(bodies[b].parent) {
                Ok(p) => b = p,
                Err(_) => return false,
            }
        };
        (0..bodies.len()).filter(|&b| below(b)).map(|b| format!("b == {b}")).collect::<Vec<_>>().join(" || ")
    };
    let moved: Vec<String> = (0..nv).map(moves).collect();
    for c in 0..MAX_CON {
        w!("if {c}u < n_con {{");
        w!("let con = contacts[env * MAX_CON + {c}u];\n    let p = con.pos.xyz;\n    let n = con.normal.xyz;");
        w!("let t1 = tangent(n);\n    let t2 = cross(n, t1);\n    let b = con.body_b;");
        // J over the arm: the point's velocity along n, t1, t2 per unit qdot_k of body_b's dofs
        // (body_a is the ground or the box).
        for (k, &kb) in dof_body.iter().enumerate() {
            let jl = if bodies[kb].jnt_type == JNT_HINGE { format!("cross(ja{k}, p - xp{kb})") } else { format!("ja{k}") };
            w!(
                "let jl{k} = {jl};\n    cj{c}_{k} = select(vec3<f32>(0.0), vec3<f32>(dot(jl{k}, n), dot(jl{k}, t1), dot(jl{k}, t2)), {});",
                moved[k]
            );
            w!("var x{k} = cj{c}_{k};");
        }
        tree::chol_solve(o, nv);
        for k in 0..nv {
            w!("cc{c}_{k} = x{k};");
        }
        w!("var a = {};", (0..nv).map(|k| format!("cj{c}_{k} * cc{c}_{k}")).collect::<Vec<_>>().join(" + "));
        // The box's slots: + (velocity of the box's point p) for body_b, - for body_a.
        w!("if free {{\n    let sb = select(0.0, 1.0, b == CON_BOX) - select(0.0, 1.0, con.body_a == CON_BOX);");
        w!("let rn = cross(p - box_c, n);\n    let r1 = cross(p - box_c, t1);\n    let r2 = cross(p - box_c, t2);");
        for (k, e) in ["x", "y", "z"].iter().enumerate() {
            w!("cb{c}_{k} = sb * vec3<f32>(n.{e}, t1.{e}, t2.{e});\n    cb{c}_{} = sb * vec3<f32>(rn.{e}, r1.{e}, r2.{e});", k + 3);
            w!("ccb{c}_{k} = cb{c}_{k} / bx.mass;");
        }
        for (d, e) in ["x", "y", "z"].iter().enumerate() {
            w!("let cw{d} = inertia_solve(box_q, bx.inertia, vec3<f32>(cb{c}_3.{e}, cb{c}_4.{e}, cb{c}_5.{e}));");
        }
        for (k, e) in ["x", "y", "z"].iter().enumerate() {
            w!("ccb{c}_{} = vec3<f32>(cw0.{e}, cw1.{e}, cw2.{e});", k + 3);
        }
        w!("a += {};\n    }}", (0..6).map(|k| format!("cb{c}_{k} * ccb{c}_{k}")).collect::<Vec<_>>().join(" + "));
        w!("cr{c} = softness(a.x);\n    ca{c} = max(a, vec3<f32>(1e-12)) + vec3<f32>(cr{c}, 0.0, 0.0);");
        w!("let dist = con.pos.w;\n    crhs{c} = select(-RECOVERY * dist / h, -dist / h, dist >= 0.0);");
        w!("cmu{c} = con.normal.w;\n    ck{c} = con.key;\n    cl{c} = last_impulse(env, {c}u, con.key);");
        for e in ["x", "y", "z"] {
            apply(o, nv, c, e, &format!("cl{c}.{e}"));
        }
        w!("}}");
    }
    w!("}}");
}

/// v += (M^-1 J^T of slot c's row e) dl.
fn apply(o: &mut String, nv: usize, c: usize, e: &str, dl: &str) {
    for k in 0..nv {
        wgsl!(o, "v{k} += cc{c}_{k}.{e} * {dl};");
    }
    wgsl!(o, "if free {{");
    for k in 0..6 {
        wgsl!(o, "vb{k} += ccb{c}_{k}.{e} * {dl};");
    }
    wgsl!(o, "}}");
}

/// J v of slot c's row e, as the variable `name`.
fn dot(o: &mut String, nv: usize, c: usize, e: &str, name: &str) {
    wgsl!(o, "var {name} = {};", (0..nv).map(|k| format!("cj{c}_{k}.{e} * v{k}")).collect::<Vec<_>>().join(" + "));
    wgsl!(o, "if free {{\n    {name} += {};\n    }}", (0..6).map(|k| format!("cb{c}_{k}.{e} * vb{k}")).collect::<Vec<_>>().join(" + "));
}

/// Projected Gauss-Seidel, at most ITERS sweeps over the rows in order, until one changes no
/// velocity by more than CONVERGED.
fn sweeps(o: &mut String, nv: usize) {
    macro_rules! w {
        ($($t:tt)*) => { wgsl!(o, $($t)*) };
    }
    w!("for (var it = 0u; it < ITERS; it++) {{\n    var change = 0.0;");
    for i in 0..nv {
        w!("if lim{i} {{\n    let l = max(ll{i} - (ls{i} * v{i} - lr{i}) / la{i}, 0.0);\n    let dl = l - ll{i};");
        for k in 0..nv {
            w!("v{k} += lc{i}_{k} * dl;");
        }
        w!("change = max(change, abs(dl) * la{i});\n    ll{i} = l;\n    }}");
    }
    for c in 0..MAX_CON {
        w!("if {c}u < n_con {{");
        dot(o, nv, c, "x", "jn");
        w!("let l = max(cl{c}.x - (jn - crhs{c} + cr{c} * cl{c}.x) / ca{c}.x, 0.0);\n    let dl = l - cl{c}.x;");
        apply(o, nv, c, "x", "dl");
        w!("change = max(change, abs(dl) * ca{c}.x);\n    cl{c}.x = l;");
        dot(o, nv, c, "y", "j1");
        dot(o, nv, c, "z", "j2");
        w!("let lt = friction_step(cl{c}.yz, vec2<f32>(j1, j2), ca{c}.yz, cmu{c} * l);\n    let dt = lt - cl{c}.yz;");
        apply(o, nv, c, "y", "dt.x");
        apply(o, nv, c, "z", "dt.y");
        w!("change = max(change, max(abs(dt.x) * ca{c}.y, abs(dt.y) * ca{c}.z));\n    cl{c} = vec3<f32>(l, lt);\n    }}");
    }
    w!("if change < CONVERGED {{\n    break;\n    }}\n    }}");
}
