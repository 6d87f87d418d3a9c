// Constraint solver and integration, one thread per environment: joint limits and the contacts of
// collide.wgsl, solved together in joint space over the arm's dofs and the box's 6 (nv + 6 in all),
// then the step. CPU twin: src/cpu/solve.rs. Dispatcher: src/sim/solve.rs.
//
// Each constraint is a row J of the velocity vector (arm qvel, then box linear and angular velocity,
// world). The unconstrained velocity is dynamics.wgsl's; its implicit mass matrix M + h(D + Kv)
// (factored there) and the box's mass and inertia give each row's response M^-1 J^T. Projected
// Gauss-Seidel on impulses, ITERS sweeps at most:
// - joint limit (one per dof leaving its range): J qvel >= the velocity that stops at the limit, or
//   removes RECOVERY of a violation per substep;
// - contact normal: relative velocity along the normal >= -gap / h when apart (speculative: it may
//   close the gap this substep but not cross it), >= RECOVERY depth / h when penetrating;
// - contact friction: two tangent rows in a circular cone |lambda_t| <= mu lambda_n.
// Limits and friction are hard, contact normals soft (IMPEDANCE); depth is recovered at a fixed
// rate rather than by MuJoCo's spring-damper reference. Warm start: each contact's impulses begin
// where the last substep's solve left those of the contact with its key (collide.wgsl; a new contact
// and the limits begin at 0). A held or resting contact changes little between substeps, so it
// starts near its solution and the sweeps of successive substeps add up: 8 warm sweeps hold a
// squeezed box as 16 cold ones did, at half the cost. Then qpos += h qvel, and the free box moves
// semi-implicitly with its
// angular momentum kept through the rotation (so a tumbling box gains no energy). A fixed box has
// infinite mass: it never moves.
//
// | binding | name        | shape            | meaning                                           | unit       |
// |---------|-------------|------------------|---------------------------------------------------|------------|
// | 0       | dims        | Dims             | n_env, n_body, nq, nv                             |            |
// | 1       | bodies      | (n_body) Body    | the model                                         |            |
// | 2       | dofs        | (nv) Dof         | joint ranges                                      |            |
// | 3       | opt         | Opt              | gravity, substep                                  | m/s^2, s   |
// | 4       | qpos        | (n_env, nq)      | joint positions (in, out)                         | rad, m     |
// | 5       | qvel        | (n_env, nv)      | joint velocities (out)                            | rad/s, m/s |
// | 6       | qvel_smooth | (n_env, nv)      | unconstrained new velocities (in)                 | rad/s, m/s |
// | 7       | qld         | (n_env, nv, nv)  | Cholesky factor of M + h(D + Kv), lower (in)      |            |
// | 8       | boxes       | (n_env) FreeBox  | mass, inertia, free                               |            |
// | 9       | box_pose    | (n_env, 7)       | centre + orientation (in, out)                    | m, wxyz    |
// | 10      | box_vel     | (n_env, 6)       | linear, then angular velocity, world (in, out)    | m/s, rad/s |
// | 11      | contacts    | (n_env, MAX_CON) | Contact (in)                                      |            |
// | 12      | ncon        | (n_env) u32      | valid contacts (in)                               |            |
// | 13      | efc         | (nv + 3 MAX_CON, 2, nv + 6, n_env) | scratch: rows' J, M^-1 J^T     |            |
// | 14      | impulse     | (n_env, MAX_CON) | Impulse: the last solve's, by contact (in, out)   | N s        |
// Bindings 0 and 1 are declared by the include (shared/tree.wgsl).

//!include shared/tree.wgsl
//!include shared/linalg.wgsl

@group(0) @binding(2) var<storage, read_write> dofs: array<Dof>;
@group(0) @binding(3) var<storage, read_write> opt: Opt;
@group(0) @binding(4) var<storage, read_write> qpos: array<f32>;
@group(0) @binding(5) var<storage, read_write> qvel: array<f32>;
@group(0) @binding(6) var<storage, read_write> qvel_smooth: array<f32>;
@group(0) @binding(7) var<storage, read_write> qld: array<f32>;
@group(0) @binding(8) var<storage, read_write> boxes: array<FreeBox>;
@group(0) @binding(9) var<storage, read_write> box_pose: array<f32>;
@group(0) @binding(10) var<storage, read_write> box_vel: array<f32>;
@group(0) @binding(11) var<storage, read_write> contacts: array<Contact>;
@group(0) @binding(12) var<storage, read_write> ncon: array<u32>;
@group(0) @binding(13) var<storage, read_write> efc: array<f32>;
@group(0) @binding(14) var<storage, read_write> impulse: array<Impulse>;

// Sweeps at most: where the gripper works the box, 16 cold sweeps took 1.7x as long as building the rows.
const ITERS: u32 = 8u;
// A sweep that changes no velocity by more than this (m/s, rad/s) ends the solve early.
const CONVERGED: f32 = 1e-5;
// Contact normals are soft, as MuJoCo's constraints: each normal impulse is regularised by
// R = A (1 - d) / d (A its effective inverse mass, d the impedance), which spreads a load evenly
// over the points of a face instead of wherever Gauss-Seidel happens to put it (a pad pressed on
// the box then resists twisting with all its corners). Friction and joint limits stay hard:
// regularised friction lets a resting box creep.
const IMPEDANCE: f32 = 0.9;
// Share of a limit violation or a contact's depth removed per substep: stable, no bounce.
const RECOVERY: f32 = 0.2;
const MAX_ROW: u32 = MAX_DOF + 3u * MAX_CON;
const ROW_BOUND: u32 = 0u;    // lambda >= 0: a joint limit or a contact normal
const ROW_FRICTION: u32 = 1u; // with the next row: |lambda| <= mu * lambda of the row before

// The rows of this environment's solve. J and M^-1 J^T live in the efc buffer (a GPU thread has
// little fast memory, and WGSL would zero-fill a private array of this size on every launch),
// environment fastest: neighbouring threads, which mostly visit the same slot, read neighbouring
// floats (one memory transaction on a GPU, one cache line on a CPU's SIMD lanes).
// A row's width (nv + 6), the environments and this one, kept here: storage may alias, so the
// compiler would reload dims at every access.
var<private> efc_width: u32;
var<private> efc_envs: u32;
var<private> efc_env: u32;
var<private> row_a: array<f32, MAX_ROW>;     // J M^-1 J^T + row_r
var<private> row_r: array<f32, MAX_ROW>;     // regularisation (softness)
var<private> row_rhs: array<f32, MAX_ROW>;
var<private> row_lambda: array<f32, MAX_ROW>;
var<private> row_mu: array<f32, MAX_ROW>;
var<private> row_kind: array<u32, MAX_ROW>;
var<private> row_lo: array<u32, MAX_ROW>;      // J's nonzero slots: lo..hi
var<private> row_hi: array<u32, MAX_ROW>;
var<private> n_row: u32;

// Slot k of row r's J, and of its M^-1 J^T.
fn j_at(r: u32, k: u32) -> u32 {
    return ((2u * r) * efc_width + k) * efc_envs + efc_env;
}

fn c_at(r: u32, k: u32) -> u32 {
    return ((2u * r + 1u) * efc_width + k) * efc_envs + efc_env;
}

var<private> vel: array<f32, 22>;  // MAX_DOF + 6: arm, then box
var<private> nvt: u32; // velocity slots in use: the arm's, then the box's 6 where it is free
var<private> box: FreeBox;
var<private> box_c: vec3<f32>;
var<private> box_q: vec4<f32>;

// Inertia (world frame) times x, and its inverse times x, for orientation r.
fn inertia_mul(r: vec4<f32>, inertia: vec3<f32>, x: vec3<f32>) -> vec3<f32> {
    return quat_rotate(r, inertia * quat_rotate(quat_conj(r), x));
}

fn inertia_solve(r: vec4<f32>, inertia: vec3<f32>, x: vec3<f32>) -> vec3<f32> {
    return quat_rotate(r, quat_rotate(quat_conj(r), x) / inertia);
}

fn row_dot_vel(r: u32) -> f32 {
    var s = 0.0;
    for (var k = row_lo[r]; k < row_hi[r]; k++) {
        s += efc[j_at(r, k)] * vel[k];
    }
    return s;
}

fn row_apply(r: u32, dl: f32) {
    for (var k = row_lo[r]; k < row_hi[r]; k++) {
        vel[k] += efc[c_at(r, k)] * dl;
    }
}

fn clear_row(r: u32) {
    for (var k = 0u; k < nvt; k++) {
        efc[j_at(r, k)] = 0.0;
    }
}

// Row n_row gets its J (already in efc), response, effective mass and softness; then n_row++.
// Its J is zero outside slots lo..hi (a row without the arm starts at nv, one without the free box
// ends there): those slots are skipped, which changes no result, as they would only add zeros.
fn finish_row(kind: u32, rhs: f32, mu: f32, soft: bool, lo: u32, hi: u32) {
    let r = n_row;
    let nv = n_dof();
    row_lo[r] = lo;
    row_hi[r] = hi;
    if lo == 0u {
        for (var i = 0u; i < nv; i++) {
            lin_x[i] = efc[j_at(r, i)];
        }
        chol_solve(nv);
        for (var i = 0u; i < nv; i++) {
            efc[c_at(r, i)] = lin_x[i];
        }
    }
    if hi > nv {
        let jv = vec3<f32>(efc[j_at(r, nv)], efc[j_at(r, nv + 1u)], efc[j_at(r, nv + 2u)]);
        let jw = vec3<f32>(efc[j_at(r, nv + 3u)], efc[j_at(r, nv + 4u)], efc[j_at(r, nv + 5u)]);
        let cv = jv / box.mass;
        let cw = inertia_solve(box_q, box.inertia, jw);
        for (var k = 0u; k < 3u; k++) {
            efc[c_at(r, nv + k)] = cv[k];
            efc[c_at(r, nv + 3u + k)] = cw[k];
        }
    }
    var a = 0.0;
    for (var k = lo; k < hi; k++) {
        a += efc[j_at(r, k)] * efc[c_at(r, k)];
    }
    let reg = select(0.0, a * (1.0 - IMPEDANCE) / IMPEDANCE, soft);
    row_a[r] = max(a, 1e-12) + reg;
    row_r[r] = reg;
    row_rhs[r] = rhs;
    row_lambda[r] = 0.0;
    row_mu[r] = mu;
    row_kind[r] = kind;
    n_row = r + 1u;
}

// Adds sign * (velocity of point p of body `who` along d) to row r's J.
fn add_point(r: u32, who: i32, p: vec3<f32>, d: vec3<f32>, sign: f32) {
    let nv = n_dof();
    if who == CON_BOX && box.free != 0u {
        let t = cross(p - box_c, d);
        for (var k = 0u; k < 3u; k++) {
            efc[j_at(r, nv + k)] += sign * d[k];
            efc[j_at(r, nv + 3u + k)] += sign * t[k];
        }
    } else if who >= 0 {
        for (var i = 0u; i < nv; i++) {
            efc[j_at(r, i)] += sign * dot(jlin[i], d);
        }
    }
}

// Whether dof i leaves its range this substep at velocity vel[i].
fn leaves_range(i: u32, h: f32) -> bool {
    let rg = dofs[i].range;
    let qn = q[i] + h * vel[i];
    return rg.x <= rg.y && (qn < rg.x || qn > rg.y);
}

// The impulses (normal, tangents) the last solve left on the contact with this key; 0 for a new one.
fn last_impulse(env: u32, c: u32, key: u32) -> vec3<f32> {
    // Most contacts keep their slot; the others are searched (used slots come first).
    var w = impulse[env * MAX_CON + c];
    for (var s = 0u; w.key != key && s < MAX_CON; s++) {
        w = impulse[env * MAX_CON + s];
        if w.key == NO_KEY {
            break;
        }
    }
    return select(vec3<f32>(0.0), vec3<f32>(w.n, w.t1, w.t2), w.key == key);
}

// Builds the rows of this environment's limits and contacts and solves them: vel changes.
fn constrain(env: u32, h: f32) {
    n_row = 0u;
    let nv = n_dof();
    for (var i = 0u; i < nv * nv; i++) {
        lin_a[i] = qld[env * dims.nv * dims.nv + i];
    }
    for (var i = 0u; i < nv; i++) {
        if leaves_range(i, h) {
            let rg = dofs[i].range;
            let lower = q[i] + h * vel[i] < rg.x;
            let s = select(-1.0, 1.0, lower);
            let e = s * (select(rg.y, rg.x, lower) - q[i]); // > 0: already past the limit
            clear_row(n_row);
            efc[j_at(n_row, i)] = s;
            finish_row(ROW_BOUND, e / h * select(1.0, RECOVERY, e > 0.0), 0.0, false, 0u, nv);
        }
    }

    // Contacts: a normal and two tangent rows each.
    tree_fk();
    let first = n_row;
    let n_con = min(ncon[env], MAX_CON);
    for (var c = 0u; c < n_con; c++) {
        let con = contacts[env * MAX_CON + c];
        let p = con.pos.xyz;
        let n = con.normal.xyz;
        let t1 = normalize(select(cross(n, vec3<f32>(1.0, 0.0, 0.0)), cross(n, vec3<f32>(0.0, 1.0, 0.0)), abs(n.x) > 0.5));
        let t2 = cross(n, t1);
        if con.body_b >= 0 {
            tree_jacobian(u32(con.body_b), p);
        }
        let dirs = array<vec3<f32>, 3>(n, t1, t2);
        for (var d = 0u; d < 3u; d++) {
            clear_row(n_row + d);
            add_point(n_row + d, con.body_b, p, dirs[d], 1.0);
            add_point(n_row + d, con.body_a, p, dirs[d], -1.0);
        }
        let dist = con.pos.w;
        let lo = select(nv, 0u, con.body_b >= 0);
        let hi = select(nv, nvt, con.body_a == CON_BOX || con.body_b == CON_BOX);
        finish_row(ROW_BOUND, select(-RECOVERY * dist / h, -dist / h, dist >= 0.0), 0.0, true, lo, hi);
        finish_row(ROW_FRICTION, 0.0, con.normal.w, false, lo, hi);
        finish_row(ROW_FRICTION, 0.0, con.normal.w, false, lo, hi);
    }
    for (var c = 0u; c < n_con; c++) {
        let w = last_impulse(env, c, contacts[env * MAX_CON + c].key);
        for (var d = 0u; d < 3u; d++) {
            row_lambda[first + 3u * c + d] = w[d];
            row_apply(first + 3u * c + d, w[d]);
        }
    }

    for (var it = 0u; it < ITERS; it++) {
        var change = 0.0; // the largest velocity change of this sweep
        var r = 0u;
        loop {
            if r >= n_row {
                break;
            }
            if row_kind[r] == ROW_FRICTION {
                var l = vec2<f32>(row_lambda[r] - row_dot_vel(r) / row_a[r], row_lambda[r + 1u] - row_dot_vel(r + 1u) / row_a[r + 1u]);
                let limit = row_mu[r] * row_lambda[r - 1u];
                let len = length(l);
                if len > limit {
                    l *= limit / len;
                }
                let dl = l - vec2<f32>(row_lambda[r], row_lambda[r + 1u]);
                row_apply(r, dl.x);
                row_apply(r + 1u, dl.y);
                change = max(change, max(abs(dl.x) * row_a[r], abs(dl.y) * row_a[r + 1u]));
                row_lambda[r] = l.x;
                row_lambda[r + 1u] = l.y;
                r += 2u;
            } else {
                let l = max(row_lambda[r] - (row_dot_vel(r) - row_rhs[r] + row_r[r] * row_lambda[r]) / row_a[r], 0.0);
                let dl = l - row_lambda[r];
                row_apply(r, dl);
                change = max(change, abs(dl) * row_a[r]);
                row_lambda[r] = l;
                r += 1u;
            }
        }
        if change < CONVERGED {
            break;
        }
    }
    for (var c = 0u; c < MAX_CON; c++) {
        var w = NO_IMPULSE;
        if c < n_con {
            let r = first + 3u * c;
            w = Impulse(contacts[env * MAX_CON + c].key, row_lambda[r], row_lambda[r + 1u], row_lambda[r + 2u]);
        }
        impulse[env * MAX_CON + c] = w;
    }
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let env = gid.x;
    if env >= dims.n_env {
        return;
    }
    let h = opt.timestep;
    let nv = n_dof();
    efc_width = nv + 6u;
    efc_envs = dims.n_env;
    efc_env = env;
    nvt = nv + select(0u, 6u, boxes[env].free != 0u);
    for (var i = 0u; i < nv; i++) {
        q[i] = qpos[env * dims.nq + i];
        vel[i] = qvel_smooth[env * dims.nv + i];
    }
    box = boxes[env];
    box_c = vec3<f32>(box_pose[env * 7u], box_pose[env * 7u + 1u], box_pose[env * 7u + 2u]);
    box_q = vec4<f32>(box_pose[env * 7u + 3u], box_pose[env * 7u + 4u], box_pose[env * 7u + 5u], box_pose[env * 7u + 6u]);
    let free = box.free != 0u;
    for (var k = 0u; k < 3u; k++) {
        vel[nv + k] = select(0.0, box_vel[env * 6u + k] + h * opt.gravity[k], free);
        vel[nv + 3u + k] = select(0.0, box_vel[env * 6u + 3u + k], free);
    }
    var busy = ncon[env] > 0u;
    for (var i = 0u; i < nv; i++) {
        busy = busy || leaves_range(i, h);
    }
    if busy {
        constrain(env, h);
    } else if impulse[env * MAX_CON].key != NO_KEY {
        for (var c = 0u; c < MAX_CON; c++) {
            impulse[env * MAX_CON + c] = NO_IMPULSE;
        }
    }

    for (var i = 0u; i < nv; i++) {
        qvel[env * dims.nv + i] = vel[i];
        qpos[env * dims.nq + i] = q[i] + h * vel[i];
    }
    if free {
        let v = vec3<f32>(vel[nv], vel[nv + 1u], vel[nv + 2u]);
        let w0 = vec3<f32>(vel[nv + 3u], vel[nv + 4u], vel[nv + 5u]);
        // Semi-implicit step; the new orientation's inertia carries the same angular momentum.
        let momentum = inertia_mul(box_q, box.inertia, w0);
        let p = box_c + h * v;
        let r = quat_normalize(box_q + 0.5 * h * quat_mul(vec4<f32>(0.0, w0), box_q));
        let w = inertia_solve(r, box.inertia, momentum);
        for (var i = 0u; i < 3u; i++) {
            box_pose[env * 7u + i] = p[i];
            box_vel[env * 6u + i] = v[i];
            box_vel[env * 6u + 3u + i] = w[i];
        }
        for (var i = 0u; i < 4u; i++) {
            box_pose[env * 7u + 3u + i] = r[i];
        }
    }
}
