// The smooth dynamics of one physics substep of the articulated arm, one thread per environment:
// kinematics, mass matrix (composite rigid bodies, with armature), bias forces (gravity, Coriolis and
// centrifugal, by recursive Newton-Euler), PD actuators with force limits, joint damping, then
// MuJoCo's implicitfast velocity: (M + h (damping + kv of unsaturated actuators)) qacc = f,
// qvel_smooth = qvel + h qacc. The state is not changed: solve.wgsl adds joint limits and contacts
// to that velocity and steps qpos.
// CPU twin: src/cpu/dynamics.rs. Dispatcher: src/sim/dynamics.rs.
//
// | binding | name        | shape           | meaning                                       | unit       |
// |---------|-------------|-----------------|-----------------------------------------------|------------|
// | 0       | dims        | Dims            | n_env, n_body, nq, nv                         |            |
// | 1       | bodies      | (n_body) Body   | the model                                     |            |
// | 2       | dofs        | (nv) Dof        | limits, armature, damping, PD gains           |            |
// | 3       | opt         | Opt             | gravity, substep                              | m/s^2, s   |
// | 4       | qpos        | (n_env, nq)     | joint positions (in)                          | rad, m     |
// | 5       | qvel        | (n_env, nv)     | joint velocities (in)                         | rad/s, m/s |
// | 6       | ctrl        | (n_env, nv)     | PD position targets (in)                      | rad, m     |
// | 7       | qm          | (n_env, nv, nv) | mass matrix incl. armature, at the input      | kg m^2, kg |
// | 8       | qfrc_bias   | (n_env, nv)     | bias forces at the input state (out)          | N m, N     |
// | 9       | qvel_smooth | (n_env, nv)     | the new velocity without constraints (out)    | rad/s, m/s |
// | 10      | qld         | (n_env, nv, nv) | Cholesky factor of M + h(D + Kv), lower (out) |            |
// Bindings 0 to 5 are declared by the includes (shared/tree.wgsl, shared/joint_space.wgsl).

//!include shared/joint_space.wgsl

@group(0) @binding(6) var<storage, read_write> ctrl: array<f32>;
@group(0) @binding(7) var<storage, read_write> qm: array<f32>;
@group(0) @binding(8) var<storage, read_write> qfrc_bias: array<f32>;
@group(0) @binding(9) var<storage, read_write> qvel_smooth: array<f32>;
@group(0) @binding(10) var<storage, read_write> qld: array<f32>;

var<private> qd: array<f32, MAX_DOF>;
var<private> bias: array<f32, MAX_DOF>;
var<private> w: array<vec3<f32>, MAX_BODY>;   // angular velocity, world
var<private> wd: array<vec3<f32>, MAX_BODY>;  // angular acceleration at qacc = 0
var<private> acc: array<vec3<f32>, MAX_BODY>; // linear acceleration of the origin at qacc = 0, plus -g
var<private> fb: array<vec3<f32>, MAX_BODY>;  // force on the body, then on its subtree
var<private> nb: array<vec3<f32>, MAX_BODY>;  // torque about the body origin, then of its subtree

var<private> inert: array<mat3x3<f32>, MAX_BODY>; // body inertia about its centre of mass, world axes
var<private> cmass: array<f32, MAX_BODY>;          // subtree mass
var<private> cmc: array<vec3<f32>, MAX_BODY>;      // subtree mass times centre of mass, world
var<private> cio: array<mat3x3<f32>, MAX_BODY>;    // subtree inertia about the world origin
var<private> sw: array<vec3<f32>, MAX_BODY>;       // motion(b) of every body, once: the walk to
var<private> sv: array<vec3<f32>, MAX_BODY>;       // the root in mass_matrix reuses each ~5 times

// A joint's motion: angular velocity and the velocity of the point at the world origin, per unit qdot.
struct Motion {
    w: vec3<f32>,
    v: vec3<f32>,
}

fn motion(b: u32) -> Motion {
    let a = joint_axis(b);
    if bodies[b].jnt_type == JNT_HINGE {
        return Motion(a, cross(xp[b], a));
    }
    return Motion(vec3<f32>(0.0), a);
}

fn body_inertia(b: u32) -> mat3x3<f32> {
    let r = xr[b];
    let rm = mat3x3<f32>(quat_rotate(r, vec3<f32>(1.0, 0.0, 0.0)), quat_rotate(r, vec3<f32>(0.0, 1.0, 0.0)), quat_rotate(r, vec3<f32>(0.0, 0.0, 1.0)));
    let d = bodies[b].inertia.xyz;
    let o = bodies[b].inertia_off.xyz; // ixy, ixz, iyz
    let ib = mat3x3<f32>(vec3<f32>(d.x, o.x, o.y), vec3<f32>(o.x, d.y, o.z), vec3<f32>(o.y, o.z, d.z));
    return rm * ib * transpose(rm);
}

// lin_a <- M by the composite rigid body algorithm, in world coordinates about the world origin:
// M[i][j] = S_j . (I_subtree(i) S_i) for every dof j on the path from dof i to the root; plus armature.
// Also fills `inert`, which rne() reuses.
fn mass_matrix(nv: u32) {
    for (var i = 0u; i < nv * nv; i++) {
        lin_a[i] = 0.0;
    }
    for (var b = 0u; b < n_body(); b++) {
        let m = bodies[b].com_mass.w;
        let c = xp[b] + quat_rotate(xr[b], bodies[b].com_mass.xyz);
        inert[b] = body_inertia(b);
        cmass[b] = m;
        cmc[b] = m * c;
        let cc = mat3x3<f32>(c * c.x, c * c.y, c * c.z);
        let id = mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0));
        cio[b] = inert[b] + (id * dot(c, c) - cc) * m;
        let s = motion(b);
        sw[b] = s.w;
        sv[b] = s.v;
    }
    for (var k = 0u; k < n_body(); k++) {
        let b = n_body() - 1u - k;
        let p = bodies[b].parent;
        if p >= 0 {
            cmass[p] += cmass[b];
            cmc[p] += cmc[b];
            cio[p] += cio[b];
        }
    }
    for (var b = 0u; b < n_body(); b++) {
        let i = bodies[b].dof_adr;
        if bodies[b].jnt_type == JNT_FIXED || i >= nv {
            continue;
        }
        let l = cio[b] * sw[b] + cross(cmc[b], sv[b]);     // angular momentum about the origin
        let p = cmass[b] * sv[b] + cross(sw[b], cmc[b]);   // linear momentum
        var k = i32(b);
        for (var guard = 0u; k >= 0 && guard < MAX_BODY; guard++) {
            let j = bodies[k].dof_adr;
            if bodies[k].jnt_type != JNT_FIXED && j < nv {
                let v = dot(sw[k], l) + dot(sv[k], p);
                lin_a[i * nv + j] = v;
                lin_a[j * nv + i] = v;
            }
            k = bodies[k].parent;
        }
    }
    for (var i = 0u; i < nv; i++) {
        lin_a[i * nv + i] += dofs[i].armature;
    }
}

// bias <- the joint forces that hold the tree at qacc = 0 against gravity and velocity products.
fn rne(nv: u32) {
    for (var b = 0u; b < n_body(); b++) {
        let body = bodies[b];
        var wp = vec3<f32>(0.0);
        var wdp = vec3<f32>(0.0);
        var ap = -opt.gravity; // gravity as an upward acceleration of the world
        var op = vec3<f32>(0.0);
        if body.parent >= 0 {
            wp = w[body.parent];
            wdp = wd[body.parent];
            ap = acc[body.parent];
            op = xp[body.parent];
        }
        let d = xp[b] - op;
        var wb = wp;
        var wdb = wdp;
        var ab = ap + cross(wdp, d) + cross(wp, cross(wp, d));
        if body.jnt_type != JNT_FIXED {
            let s = joint_axis(b) * qd[body.dof_adr];
            if body.jnt_type == JNT_HINGE {
                wb = wp + s;
                wdb = wdp + cross(wp, s);
            } else {
                ab = ab + 2.0 * cross(wp, s);
            }
        }
        w[b] = wb;
        wd[b] = wdb;
        acc[b] = ab;
        let r = quat_rotate(xr[b], body.com_mass.xyz);
        let f = body.com_mass.w * (ab + cross(wdb, r) + cross(wb, cross(wb, r)));
        fb[b] = f;
        nb[b] = inert[b] * wdb + cross(wb, inert[b] * wb) + cross(r, f);
    }
    // Children come after parents: walking backwards, each subtree is complete when reached.
    for (var k = 0u; k < n_body(); k++) {
        let b = n_body() - 1u - k;
        let body = bodies[b];
        if body.jnt_type != JNT_FIXED && body.dof_adr < nv {
            let axis = joint_axis(b);
            bias[body.dof_adr] = select(dot(axis, fb[b]), dot(axis, nb[b]), body.jnt_type == JNT_HINGE);
        }
        if body.parent >= 0 {
            let p = u32(body.parent);
            fb[p] += fb[b];
            nb[p] += nb[b] + cross(xp[b] - xp[p], fb[b]);
        }
    }
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let env = gid.x;
    if env >= dims.n_env {
        return;
    }
    let nv = n_dof();
    for (var i = 0u; i < nv; i++) {
        q[i] = qpos[env * dims.nq + i];
        qd[i] = qvel[env * dims.nv + i];
    }
    tree_fk();
    mass_matrix(nv);
    rne(nv);
    for (var i = 0u; i < nv * nv; i++) {
        qm[env * dims.nv * dims.nv + i] = lin_a[i];
    }
    let h = opt.timestep;
    for (var i = 0u; i < nv; i++) {
        qfrc_bias[env * dims.nv + i] = bias[i];
        let dof = dofs[i];
        var goal = ctrl[env * dims.nv + i];
        if dof.range.x <= dof.range.y {
            goal = clamp(goal, dof.range.x, dof.range.y);
        }
        let u = dof.kp * (goal - q[i]) - dof.kv * qd[i];
        // A clamped actuator's force does not change with velocity: then its kv is not implicit
        // (as in MuJoCo's implicitfast, which skips the derivative of a saturated actuator).
        let saturated = dof.force_limit > 0.0 && abs(u) >= dof.force_limit;
        let uc = select(u, clamp(u, -dof.force_limit, dof.force_limit), dof.force_limit > 0.0);
        lin_x[i] = uc - dof.damping * qd[i] - bias[i];
        // implicit in the velocity-proportional forces: MuJoCo's implicitfast
        lin_a[i * nv + i] += h * (dof.damping + select(dof.kv, 0.0, saturated));
    }
    chol_factor(nv);
    for (var i = 0u; i < nv * nv; i++) {
        qld[env * dims.nv * dims.nv + i] = lin_a[i];
    }
    chol_solve(nv);
    for (var i = 0u; i < nv; i++) {
        qvel_smooth[env * dims.nv + i] = qd[i] + h * lin_x[i];
    }
}
