// The grasp task after the physics of a control step, one thread per environment: non-finite
// check, episode counter, keypoint reward (before any reset), done / time_out (a knocked box ends
// the episode without a time-out, where training has the box free), reset of done
// environments (robot home, box at a random pose), then the 14-float privileged observation.
// With opt.mode = RESET*, only the reset (of every environment) and the observation.
// CPU twin: src/twin/grasp_task.rs. Dispatcher: src/task/grasp.rs, which writes this stage's `fn main`
// for the model's tree (src/sim/tree.rs says why): it finds the fingers' poses at qpos, calls
// advance(), and observe() with the fingers' poses at the joint positions after it.
//
// | binding | name       | shape         | meaning                                          | unit     |
// |---------|------------|---------------|--------------------------------------------------|----------|
// | 0       | dims       | Dims          | n_env, n_body, nq, nv                            |          |
// | 1       | bodies     | (n_body) Body | the model                                        |          |
// | 2       | opt        | TaskOpt       | mode, reset ranges, reward and knock numbers, seed |          |
// | 3       | home       | (nq)          | joint positions at reset                         | rad, m   |
// | 4       | qpos       | (n_env, nq)   | joint positions (in, out at reset)               | rad, m   |
// | 5       | qvel       | (n_env, nv)   | joint velocities (in, out at reset)              | rad/s    |
// | 6       | ctrl       | (n_env, nv)   | PD targets (out at reset: home)                  | rad, m   |
// | 7       | box_pose   | (n_env, 7)    | box centre + orientation (in, out at reset)      | m, wxyz  |
// | 8       | episode    | (n_env) Episode | steps, resets so far, reward sum               |          |
// | 9       | obs        | (n_env, 14)   | finger - box pos, finger quat, box pos, box quat | m, wxyz  |
// | 10      | reward     | (n_env)       | this step's reward                               |          |
// | 11      | done       | (n_env)       | 1 if the episode ended this step                 |          |
// | 12      | time_out   | (n_env)       | 1 if it ended by the time limit                  |          |
// | 13      | final_sum  | (n_env)       | reward sum of the episode that ended, else 0     |          |
// | 14      | final_len  | (n_env)       | its length in steps, else 0                      | steps    |
// | 15      | nonfinite  | (1) atomic    | environments reset for non-finite state, total   |          |
// | 16      | box_vel    | (n_env, 6)    | box velocity (out at reset: 0; used when free)   | m/s, rad/s |

//!include shared/quat.wgsl
//!include shared/model.wgsl
//!include shared/rng.wgsl
//!include shared/task.wgsl

@group(0) @binding(0) var<storage, read_write> dims: Dims;
@group(0) @binding(1) var<storage, read_write> bodies: array<Body>;
@group(0) @binding(2) var<storage, read_write> opt: TaskOpt;
@group(0) @binding(3) var<storage, read_write> home: array<f32>;
@group(0) @binding(4) var<storage, read_write> qpos: array<f32>;
@group(0) @binding(5) var<storage, read_write> qvel: array<f32>;
@group(0) @binding(6) var<storage, read_write> ctrl: array<f32>;
@group(0) @binding(7) var<storage, read_write> box_pose: array<f32>;
@group(0) @binding(8) var<storage, read_write> episode: array<Episode>;
@group(0) @binding(9) var<storage, read_write> obs: array<f32>;
@group(0) @binding(10) var<storage, read_write> reward: array<f32>;
@group(0) @binding(11) var<storage, read_write> done: array<f32>;
@group(0) @binding(12) var<storage, read_write> time_out: array<f32>;
@group(0) @binding(13) var<storage, read_write> final_sum: array<f32>;
@group(0) @binding(14) var<storage, read_write> final_len: array<f32>;
@group(0) @binding(15) var<storage, read_write> nonfinite: array<atomic<u32>>;
@group(0) @binding(16) var<storage, read_write> box_vel: array<f32>;

// Inf and NaN have all exponent bits set; a bit test survives fast-math compilers.
fn finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) != 0x7f800000u;
}

// Keypoint k of a frame: its origin, then -x, +x, -y, +y, -z, +z at distance opt.keypoint.
fn keypoint(k: u32) -> vec3<f32> {
    var o = vec3<f32>(0.0);
    if k > 0u {
        o[(k - 1u) / 2u] = select(opt.keypoint, -opt.keypoint, (k & 1u) == 1u);
    }
    return o;
}

// The gripper's frame from the fingers' poses: the midpoint of the two fingers' origins, and the
// left finger's orientation.
struct Fingers {
    mid: vec3<f32>,
    quat: vec4<f32>,
}

// Sum of the distances between the gripper's and the box's keypoints.
fn keypoint_distance(f: Fingers, bp: vec3<f32>, bq: vec4<f32>) -> f32 {
    let gp = f.mid - vec3<f32>(0.0, 0.0, opt.tip_offset);
    var d = 0.0;
    for (var k = 0u; k < 7u; k++) {
        let o = keypoint(k);
        d += length(gp + quat_rotate(f.quat, o) - bp - quat_rotate(bq, o));
    }
    return d;
}

// Where reset number k (from 0) of environment env puts the box: x, y, z (lo = hi), yaw; from
// the reset's own draws, so that the knock check finds it again without storing it.
fn box_placement(env: u32, k: u32) -> vec4<f32> {
    let c = k * DRAWS_PER_RESET;
    let u = vec4<f32>(rand01(opt.seed, env, c), rand01(opt.seed, env, c + 1u), 0.0, rand01(opt.seed, env, c + 2u));
    return opt.box_lo + (opt.box_hi - opt.box_lo) * u;
}

// True where the box of environment env, at (bp, bq), has been knocked since its last reset
// (`resets` so far): moved more than opt.knock_m in the table's plane from where the reset put it,
// or tipped. Box-free training only: elsewhere knock_m is 0.
fn knocked(env: u32, resets: u32, bp: vec3<f32>, bq: vec4<f32>) -> bool {
    if opt.knock_m <= 0.0 {
        return false;
    }
    let start = box_placement(env, max(resets, 1u) - 1u).xy;
    // at reset the box's z axis is vertical (face down)
    let up = quat_rotate(bq, vec3<f32>(0.0, 0.0, 1.0));
    return length(bp.xy - start) > opt.knock_m || abs(up.z) < opt.knock_cos;
}

// The step of environment env up to its observation, with the fingers f at its qpos: non-finite
// check, counter, reward, done / time_out, and the reset where due. True where it reset: then qpos
// holds the home position.
fn advance(env: u32, f: Fingers) -> bool {
    let nq = min(dims.nq, MAX_DOF);
    let nv = min(dims.nv, MAX_DOF);
    var ok = true;
    for (var i = 0u; i < nq; i++) {
        ok = ok && finite(qpos[env * dims.nq + i]);
    }
    for (var i = 0u; i < nv; i++) {
        ok = ok && finite(qvel[env * dims.nv + i]);
    }
    let bp = vec3<f32>(box_pose[env * 7u], box_pose[env * 7u + 1u], box_pose[env * 7u + 2u]);
    let bq = vec4<f32>(box_pose[env * 7u + 3u], box_pose[env * 7u + 4u], box_pose[env * 7u + 5u], box_pose[env * 7u + 6u]);
    for (var k = 0u; k < 4u; k++) {
        ok = ok && finite(bq[k]) && (k == 3u || finite(bp[k]));
    }

    var ep = episode[env];
    var r = 0.0;
    var tout = false;
    var reset = opt.mode != MODE_STEP;
    if opt.mode == MODE_STEP {
        ep.len += 1u;
        if ok {
            r = exp(-keypoint_distance(f, bp, bq)) * opt.reward_scale * opt.dt;
        } else {
            atomicAdd(&nonfinite[0], 1u);
        }
        let knock = ok && knocked(env, ep.resets, bp, bq);
        tout = ok && !knock && ep.len > opt.max_len;
        reset = tout || !ok || knock;
        ep.sum += r;
    }
    reward[env] = r;
    done[env] = select(0.0, 1.0, reset && opt.mode == MODE_STEP);
    time_out[env] = select(0.0, 1.0, tout);
    final_sum[env] = select(0.0, ep.sum, reset && opt.mode == MODE_STEP);
    final_len[env] = select(0.0, f32(ep.len), reset && opt.mode == MODE_STEP);

    if reset {
        for (var i = 0u; i < nq; i++) {
            qpos[env * dims.nq + i] = home[i];
            ctrl[env * dims.nv + i] = home[i];
        }
        for (var i = 0u; i < nv; i++) {
            qvel[env * dims.nv + i] = 0.0;
        }
        for (var k = 0u; k < 6u; k++) {
            box_vel[env * 6u + k] = 0.0;
        }
        let s = box_placement(env, ep.resets);
        let q = quat_mul(quat_axis_angle(vec3<f32>(0.0, 0.0, 1.0), s.w), vec4<f32>(0.0, 1.0, 0.0, 0.0));
        for (var k = 0u; k < 3u; k++) {
            box_pose[env * 7u + k] = s[k];
        }
        for (var k = 0u; k < 4u; k++) {
            box_pose[env * 7u + 3u + k] = q[k];
        }
        let spread = rand01(opt.seed, env, ep.resets * DRAWS_PER_RESET + 3u);
        ep.len = select(0u, min(u32(spread * f32(opt.max_len)), opt.max_len - 1u), opt.mode == MODE_RESET_SPREAD);
        ep.sum = 0.0;
        ep.resets += 1u;
    }
    episode[env] = ep;
    return reset;
}

// The privileged observation of environment env, with the fingers f and the box at its box_pose.
fn observe(env: u32, f: Fingers) {
    let b = env * 7u;
    let bp = vec3<f32>(box_pose[b], box_pose[b + 1u], box_pose[b + 2u]);
    let bq = vec4<f32>(box_pose[b + 3u], box_pose[b + 4u], box_pose[b + 5u], box_pose[b + 6u]);
    let fp = f.mid;
    let fq = f.quat;
    let o = env * N_OBS;
    let v = array<f32, 14>(fp.x - bp.x, fp.y - bp.y, fp.z - bp.z, fq.x, fq.y, fq.z, fq.w, bp.x, bp.y, bp.z, bq.x, bq.y, bq.z, bq.w);
    for (var k = 0u; k < N_OBS; k++) {
        obs[o + k] = v[k];
    }
}
