// The robot model as the GPU sees it: read-only, shared by all environments. Each struct is mirrored by
// a #[repr(C)] struct in src/layout/model.rs (named there); a test checks both layouts agree.

const JNT_FIXED: u32 = 0u;
const JNT_HINGE: u32 = 1u;
const JNT_SLIDE: u32 = 2u;

// Largest tree a kernel handles (per-thread scratch arrays); the model loader enforces it.
const MAX_BODY: u32 = 16u;
const MAX_DOF: u32 = 16u;

// One body (link) in tree order: parents come before children. Frame at q = 0 relative to the parent.
struct Body {
    pos: vec4<f32>,         // xyz: origin in the parent frame (m)
    quat: vec4<f32>,        // orientation in the parent frame (w, x, y, z)
    axis: vec4<f32>,        // xyz: joint axis in this body's frame (unit)
    com_mass: vec4<f32>,    // xyz: centre of mass in this body's frame (m); w: mass (kg)
    inertia: vec4<f32>,     // xyz: ixx, iyy, izz about the centre of mass, body axes (kg m^2)
    inertia_off: vec4<f32>, // xyz: ixy, ixz, iyz (kg m^2)
    parent: i32,            // -1 for the root
    jnt_type: u32,          // JNT_*
    qpos_adr: u32,          // first qpos slot of the joint (unused for JNT_FIXED)
    dof_adr: u32,           // first dof (qvel slot) of the joint (unused for JNT_FIXED)
}

// One degree of freedom (a qvel slot) and its PD position actuator.
struct Dof {
    range: vec2<f32>,  // joint limits (rad or m); lower > upper means unlimited
    armature: f32,     // rotor inertia added to the mass matrix diagonal (kg m^2 or kg)
    damping: f32,      // viscous damping (N m s/rad or N s/m)
    kp: f32,           // actuator position gain (N m/rad or N/m)
    kv: f32,           // actuator velocity gain (N m s/rad or N s/m)
    force_limit: f32,  // |actuator force| bound (N m or N); 0 = unbounded
    pad0: f32,
}

// Physics options.
struct Opt {
    gravity: vec3<f32>, // m/s^2
    timestep: f32,      // one substep (s)
    friction: f32,      // Coulomb coefficient of the ground and the robot's geoms
    pad0: f32,
    pad1: f32,
    pad2: f32,
}

// IK options: the action step (ik.wgsl) and the full solve (ik_solve.wgsl).
struct IkOpt {
    damping: f32,       // lambda of damped least squares
    action_scale: f32,  // action -> (m, rad) of hand motion
    gripper: f32,       // finger target of the action step (m)
    max_iter: u32,      // full solve: iteration cap
    pos_tol: f32,       // full solve: converged below this position error (m)
    rot_tol: f32,       // full solve: ... and this rotation error (rad)
    finger0: u32,       // dofs of the two fingers (take `gripper`, not IK)
    finger1: u32,
    ranges: u32,        // 1: the action step keeps each dof's target in its range (ik.wgsl)
}

const GEOM_BOX: u32 = 0u;      // size.xyz: half extents
const GEOM_CAPSULE: u32 = 1u;  // size.x: radius, size.y: half length of the segment along local z
const GEOM_CYLINDER: u32 = 2u; // size.x: radius, size.y: half height along local z
const GEOM_SPHERE: u32 = 3u;   // size.x: radius
const GEOM_COLLIDE: u32 = 1u;  // flags bit: takes part in contacts
const GEOM_VISUAL: u32 = 2u;   // flags bit: drawn by the cameras

// A primitive attached to a body, posed in the body's frame.
struct Geom {
    pos: vec4<f32>,  // xyz: centre in the body frame (m)
    quat: vec4<f32>, // orientation in the body frame
    size: vec4<f32>, // see GEOM_* (m)
    rgba: vec4<f32>, // colour, linear 0..1
    body: u32,
    kind: u32,
    flags: u32,
    pad0: u32,
}

// Sizes of one launch; `body` is the kernel's subject (e.g. the body whose Jacobian is wanted).
struct Dims {
    n_env: u32,
    n_body: u32,
    nq: u32,
    nv: u32,
    body: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

// The task's box as a rigid body of its own, one per environment. free = 0: fixed where it is
// (training); 1: a 6-dof free body on the ground plane (evaluation).
struct FreeBox {
    half: vec3<f32>,    // half extents along its own axes (m)
    mass: f32,          // kg
    inertia: vec3<f32>, // principal moments about the centre, box axes (kg m^2)
    friction: f32,      // Coulomb coefficient against the ground
    free: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

// Contacts of one environment, found by collide.wgsl and solved by solve.wgsl: at most MAX_CON.
const MAX_CON: u32 = 16u;
const CON_GROUND: i32 = -1; // Contact.body_a / body_b: the ground plane
const CON_BOX: i32 = -2;    // ... the task's box

// One contact point between a (the ground or the box) and b (the box or an arm body).
struct Contact {
    pos: vec4<f32>,    // xyz: the point, world (m); w: distance along the normal, < 0 penetrating (m)
    normal: vec4<f32>, // xyz: unit normal from a to b; w: friction coefficient
    body_a: i32,       // CON_GROUND or CON_BOX
    body_b: i32,       // CON_BOX or an arm body index
    key: u32,          // the feature (box corner, geom and its corner or sphere): the same point
                       // keeps its key from one substep to the next (contact_key)
    pad0: u32,
}

// Contact.key: the box's corner k against the ground is k; geom g's feature f (< 24) is 8 + 24 g + f.
fn contact_key(g: u32, f: u32) -> u32 {
    return 8u + 24u * g + f;
}

// A contact's impulse from the last solve, by its key (solve.wgsl warm-starts the next from it).
const NO_KEY: u32 = 0xffffffffu;
struct Impulse {
    key: u32, // Contact.key, NO_KEY: unused
    n: f32,   // along the normal (N s)
    t1: f32,  // along the two tangents
    t2: f32,
}
const NO_IMPULSE = Impulse(NO_KEY, 0.0, 0.0, 0.0);
