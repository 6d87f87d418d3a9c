//! Twin of shaders/grasp_task.wgsl.

use super::math::{V3, add, quat_axis_angle, quat_mul, quat_rotate, scale, sub};
use super::rng::rand01;
use super::tree::Tree;
use crate::layout::model::Body;
use crate::layout::task::{DRAWS_PER_RESET, Episode, MODE_RESET_SPREAD, MODE_STEP, N_OBS, TaskOpt};

/// The task's per-environment buffers, laid out as on the GPU.
pub struct Buffers<'a> {
    pub qpos: &'a mut [f32],
    pub qvel: &'a mut [f32],
    pub ctrl: &'a mut [f32],
    pub box_pose: &'a mut [f32],
    pub episode: &'a mut [Episode],
    pub obs: &'a mut [f32],
    pub reward: &'a mut [f32],
    pub done: &'a mut [f32],
    pub time_out: &'a mut [f32],
    pub final_sum: &'a mut [f32],
    pub final_len: &'a mut [f32],
    pub nonfinite: &'a mut u32,
    pub box_vel: &'a mut [f32],
}

fn keypoint(opt: &TaskOpt, k: usize) -> V3 {
    let mut o = [0.0; 3];
    if k > 0 {
        o[(k - 1) / 2] = if k & 1 == 1 { -opt.keypoint } else { opt.keypoint };
    }
    o
}

/// Sum of the distances between the gripper's and the box's keypoints (poses in `t`).
pub fn keypoint_distance(opt: &TaskOpt, t: &Tree, bp: V3, bq: [f32; 4]) -> f32 {
    let (l, r) = (opt.left as usize, opt.right as usize);
    let gp = sub(scale(add(t.xp[l], t.xp[r]), 0.5), [0.0, 0.0, opt.tip_offset]);
    let gq = t.xr[l];
    (0..7)
        .map(|k| {
            let o = keypoint(opt, k);
            let d = sub(sub(add(gp, quat_rotate(gq, o)), bp), quat_rotate(bq, o));
            (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
        })
        .fold(0.0, |s, v| s + v)
}

/// Where reset number k of environment env puts the box: x, y, z, yaw (as the shader's `box_placement`).
fn box_placement(opt: &TaskOpt, env: u32, k: u32) -> [f32; 4] {
    let c = k * DRAWS_PER_RESET;
    let u = [rand01(opt.seed, env, c), rand01(opt.seed, env, c + 1), 0.0, rand01(opt.seed, env, c + 2)];
    std::array::from_fn(|i| opt.box_lo[i] + (opt.box_hi[i] - opt.box_lo[i]) * u[i])
}

/// Whether the box at (bp, bq) was knocked since the last of `resets` resets (as the shader's `knocked`).
fn knocked(opt: &TaskOpt, env: u32, resets: u32, bp: V3, bq: [f32; 4]) -> bool {
    if opt.knock_m <= 0.0 {
        return false;
    }
    let start = box_placement(opt, env, resets.max(1) - 1);
    let up = quat_rotate(bq, [0.0, 0.0, 1.0]);
    let (dx, dy) = (bp[0] - start[0], bp[1] - start[1]);
    (dx * dx + dy * dy).sqrt() > opt.knock_m || up[2].abs() < opt.knock_cos
}

pub fn grasp_task(bodies: &[Body], nq: usize, opt: &TaskOpt, home: &[f32], b: Buffers) {
    let nv = nq;
    let mut t = Tree::new(bodies, nq);
    for env in 0..b.episode.len() {
        t.q.copy_from_slice(&b.qpos[env * nq..][..nq]);
        let box_pose = &b.box_pose[env * 7..][..7];
        let mut bp: V3 = box_pose[..3].try_into().unwrap();
        let mut bq: [f32; 4] = box_pose[3..].try_into().unwrap();
        let ok = t.q.iter().chain(&b.qvel[env * nv..][..nv]).chain(box_pose).all(|x| x.is_finite());
        let mut ep = b.episode[env];
        let (mut r, mut tout, mut reset) = (0.0, false, opt.mode != MODE_STEP);
        if opt.mode == MODE_STEP {
            ep.len += 1;
            if ok {
                t.fk(bodies);
                r = (-keypoint_distance(opt, &t, bp, bq)).exp() * opt.reward_scale * opt.dt;
            } else {
                *b.nonfinite += 1;
            }
            let knock = ok && knocked(opt, env as u32, ep.resets, bp, bq);
            tout = ok && !knock && ep.len > opt.max_len;
            reset = tout || !ok || knock;
            ep.sum += r;
        }
        let ended = reset && opt.mode == MODE_STEP;
        b.reward[env] = r;
        b.done[env] = ended as u32 as f32;
        b.time_out[env] = tout as u32 as f32;
        b.final_sum[env] = if ended { ep.sum } else { 0.0 };
        b.final_len[env] = if ended { ep.len as f32 } else { 0.0 };
        if reset {
            t.q.copy_from_slice(home);
            b.qpos[env * nq..][..nq].copy_from_slice(home);
            b.ctrl[env * nv..][..nv].copy_from_slice(home);
            b.qvel[env * nv..][..nv].fill(0.0);
            b.box_vel[env * 6..][..6].fill(0.0);
            let env_u = env as u32;
            let s = box_placement(opt, env_u, ep.resets);
            bp = [s[0], s[1], s[2]];
            bq = quat_mul(quat_axis_angle([0.0, 0.0, 1.0], s[3]), [0.0, 1.0, 0.0, 0.0]);
            b.box_pose[env * 7..][..3].copy_from_slice(&bp);
            b.box_pose[env * 7 + 3..][..4].copy_from_slice(&bq);
            ep.len = if opt.mode == MODE_RESET_SPREAD {
                ((rand01(opt.seed, env_u, ep.resets * DRAWS_PER_RESET + 3) * opt.max_len as f32) as u32).min(opt.max_len - 1)
            } else {
                0
            };
            ep.sum = 0.0;
            ep.resets += 1;
        }
        b.episode[env] = ep;
        t.fk(bodies);
        let (l, rr) = (opt.left as usize, opt.right as usize);
        let fp = scale(add(t.xp[l], t.xp[rr]), 0.5);
        let fq = t.xr[l];
        let v = [fp[0] - bp[0], fp[1] - bp[1], fp[2] - bp[2], fq[0], fq[1], fq[2], fq[3], bp[0], bp[1], bp[2], bq[0], bq[1], bq[2], bq[3]];
        b.obs[env * N_OBS..][..N_OBS].copy_from_slice(&v);
    }
}
