// Walking the kinematic tree of one environment in registers. Every stage that includes this binds
// dims at 0 and the bodies at 1; the stage loads `q` (and what else it needs) for its environment.
// CPU twin: src/twin/tree.rs.

//!include shared/quat.wgsl
//!include shared/model.wgsl

@group(0) @binding(0) var<storage, read_write> dims: Dims;
@group(0) @binding(1) var<storage, read_write> bodies: array<Body>;

var<private> q: array<f32, MAX_DOF>;           // joint positions (nq) of this environment
var<private> xp: array<vec3<f32>, MAX_BODY>;   // body origins, world (m)
var<private> xr: array<vec4<f32>, MAX_BODY>;   // body orientations, world
var<private> jlin: array<vec3<f32>, MAX_DOF>;  // Jacobian columns: d(point)/dq_i
var<private> jang: array<vec3<f32>, MAX_DOF>;  // Jacobian columns: d(angular velocity)/dqdot_i

fn n_body() -> u32 {
    return min(dims.n_body, MAX_BODY);
}

fn n_dof() -> u32 {
    return min(dims.nv, MAX_DOF);
}

// xp, xr from q. A hinge turns its body about the body origin; a slide moves it along the axis.
fn tree_fk() {
    for (var b = 0u; b < n_body(); b++) {
        let body = bodies[b];
        var p = body.pos.xyz;
        var r = body.quat;
        if body.parent >= 0 {
            p = xp[body.parent] + quat_rotate(xr[body.parent], p);
            r = quat_mul(xr[body.parent], r);
        }
        let qj = q[min(body.qpos_adr, MAX_DOF - 1u)];
        if body.jnt_type == JNT_HINGE {
            r = quat_mul(r, quat_axis_angle(body.axis.xyz, qj));
        } else if body.jnt_type == JNT_SLIDE {
            p = p + quat_rotate(r, body.axis.xyz * qj);
        }
        xp[b] = p;
        xr[b] = quat_normalize(r);
    }
}

// World axis of body b's joint.
fn joint_axis(b: u32) -> vec3<f32> {
    return quat_rotate(xr[b], bodies[b].axis.xyz);
}

// jlin, jang for a point (world) fixed to body b: only the joints of b and its ancestors move it.
fn tree_jacobian(b: u32, point: vec3<f32>) {
    for (var i = 0u; i < MAX_DOF; i++) {
        jlin[i] = vec3<f32>(0.0);
        jang[i] = vec3<f32>(0.0);
    }
    var k = i32(b);
    for (var guard = 0u; k >= 0 && guard < MAX_BODY; guard++) {
        let body = bodies[k];
        let d = body.dof_adr;
        if body.jnt_type != JNT_FIXED && d < n_dof() {
            let axis = joint_axis(u32(k));
            if body.jnt_type == JNT_HINGE {
                jlin[d] = cross(axis, point - xp[k]); // the anchor is the body origin
                jang[d] = axis;
            } else {
                jlin[d] = axis;
            }
        }
        k = body.parent;
    }
}
