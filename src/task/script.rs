//! The scripted grasp-and-lift that follows the policy in evaluation (docs/recipe.md, "Evaluation"), and its
//! success rule. The policy leaves the open gripper around the box; the script then runs four equal
//! phases, each driving the hand with the full IK (`Sim::reach`, from the current joints, every
//! control step) to one fixed target: close the gripper at the reached pose, lift it by
//! `lift_height`, carry it to `carry_pos` (same orientation), go to `home_pose` with the gripper open.
//!
//! What evaluation reads at a phase boundary is a host `Snapshot` per environment, computed from
//! qpos and box_pose by the kinematics twin (a handful of environments: cheaper than a launch).

use crate::config::EvalConfig;
use crate::layout::task::TaskOpt;
use crate::model::pose::{quat, wxyz};
use crate::sim::{Sim, State};
use crate::twin::grasp_task::keypoint_distance;
use crate::twin::math::{V3, add, quat_rotate};
use crate::twin::tree::Tree;
use anyhow::Result;
use glam::Vec3;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    Policy,
    Close,
    Lift,
    Carry,
    Home,
}

impl Phase {
    pub const SCRIPTED: [Phase; 4] = [Phase::Close, Phase::Lift, Phase::Carry, Phase::Home];

    pub fn name(self) -> &'static str {
        match self {
            Phase::Policy => "policy",
            Phase::Close => "close",
            Phase::Lift => "lift",
            Phase::Carry => "carry",
            Phase::Home => "home",
        }
    }

    /// Whether the gripper is closed (control.gripper_closed) in this phase.
    pub fn closed(self) -> bool {
        matches!(self, Phase::Close | Phase::Lift | Phase::Carry)
    }
}

/// One environment at a phase boundary.
#[derive(Debug, Clone)]
pub struct Snapshot {
    /// The hand's position (m) and quaternion (w, x, y, z).
    pub hand: [f32; 7],
    /// The joint positions (nq; the Panda's 7 arm joints, then its 2 fingers; rad and m).
    pub qpos: Vec<f32>,
    /// The fingertip pads' centres (left, right), world frame (m).
    pub pads: [V3; 2],
    pub box_pose: [f32; 7],
    /// The reward's keypoint distance (sum over the 7 keypoints, m).
    pub keypoint_distance: f32,
}

/// Host copies of every environment of `s` (reads qpos and box_pose).
pub fn snapshot(sim: &Sim, s: &State, task: &TaskOpt) -> Result<Vec<Snapshot>> {
    let m = &sim.model;
    let (qpos, boxes): (Vec<f32>, Vec<f32>) = (sim.gpu.read(&s.qpos)?, sim.gpu.read(&s.box_pose)?);
    let mut t = Tree::new(&m.bodies, m.nq);
    Ok((0..s.n_env)
        .map(|i| {
            t.q.copy_from_slice(&qpos[i * m.nq..][..m.nq]);
            t.fk(&m.bodies);
            let b: [f32; 7] = boxes[i * 7..][..7].try_into().unwrap();
            let pad = |f: usize| add(t.xp[f], quat_rotate(t.xr[f], m.fingertip(f)));
            let (hp, hq) = (t.xp[m.hand], t.xr[m.hand]);
            Snapshot {
                hand: [hp[0], hp[1], hp[2], hq[0], hq[1], hq[2], hq[3]],
                qpos: t.q.clone(),
                pads: [pad(m.left_finger), pad(m.right_finger)],
                box_pose: b,
                keypoint_distance: keypoint_distance(task, &t, [b[0], b[1], b[2]], [b[3], b[4], b[5], b[6]]),
            }
        })
        .collect())
}

/// Whether `c` lies between the pads `a` and `b`: its projection falls on the segment a-b, and it is
/// at most `radius` from that segment.
pub fn between(c: V3, [a, b]: [V3; 2], radius: f32) -> bool {
    let (c, a, b) = (Vec3::from(c), Vec3::from(a), Vec3::from(b));
    let ab = b - a;
    let t = (c - a).dot(ab) / ab.length_squared().max(1e-12);
    (0.0..=1.0).contains(&t) && (c - (a + ab * t)).length_squared() <= radius * radius
}

pub struct Script {
    pub cfg: EvalConfig,
}

impl Script {
    pub fn new(cfg: &EvalConfig) -> Self {
        Self { cfg: cfg.clone() }
    }

    /// The phase of scripted step `k` in 0..script_steps.
    pub fn phase(&self, k: usize) -> Phase {
        Phase::SCRIPTED[(k * 4 / self.cfg.script_steps).min(3)]
    }

    /// The hand's target in `phase` for an environment whose hand the policy left at `reached`.
    pub fn target(&self, phase: Phase, reached: [f32; 7]) -> [f32; 7] {
        let [x, y, z, qw, qx, qy, qz] = reached;
        let c = &self.cfg;
        match phase {
            Phase::Policy | Phase::Close => reached,
            Phase::Lift => [x, y, z + c.lift_height, qw, qx, qy, qz],
            Phase::Carry => [c.carry_pos[0], c.carry_pos[1], c.carry_pos[2], qw, qx, qy, qz],
            Phase::Home => {
                let h = c.home_pose;
                let [qw, qx, qy, qz] = wxyz(quat([h[3], h[4], h[5], h[6]]).normalize());
                [h[0], h[1], h[2], qw, qx, qy, qz]
            }
        }
    }

    /// The hand's target at scripted step `k`: it moves from the previous phase's target (the reached
    /// pose before the first) to this phase's over the first `ramp` of the phase, straight in
    /// position and along the shorter arc in orientation, then holds it.
    pub fn target_at(&self, k: usize, reached: [f32; 7]) -> [f32; 7] {
        let quarter = self.cfg.script_steps / 4;
        let (phase, into) = (self.phase(k), k % quarter);
        let to = self.target(phase, reached);
        let ramp = (self.cfg.ramp * quarter as f32).round() as usize;
        if into + 1 >= ramp {
            return to;
        }
        let from = if k < quarter { reached } else { self.target(self.phase(k - quarter), reached) };
        let t = (into + 1) as f32 / ramp as f32;
        let pose = |p: [f32; 7]| (Vec3::new(p[0], p[1], p[2]), quat([p[3], p[4], p[5], p[6]]));
        let ((p0, q0), (p1, q1)) = (pose(from), pose(to));
        // glam's lerp is the normalised one, along the shorter arc; ends exactly on `to`'s sign.
        let q0 = if q0.dot(q1) < 0.0 { -q0 } else { q0 };
        let (p, [qw, qx, qy, qz]) = (p0.lerp(p1, t), wxyz(q0.lerp(q1, t)));
        [p.x, p.y, p.z, qw, qx, qy, qz]
    }

    /// Scripted step `k` of every environment of `s`: the step's targets go to `s.ik_goal`; then the
    /// full IK with the phase's gripper, and one control step of physics.
    pub fn step(&self, sim: &Sim, s: &State, reached: &[[f32; 7]], k: usize) {
        let goal: Vec<f32> = reached.iter().flat_map(|r| self.target_at(k, *r)).collect();
        sim.gpu.write(&s.ik_goal, &goal);
        sim.reach(s, self.phase(k).closed());
        sim.physics(s);
    }

    /// The recipe's success, judged at the end of the lift phase: the box centre at least
    /// `success_height` above `start_z` (its height at reset), and between the fingers.
    pub fn lifted(&self, start_z: f32, end_of_lift: &Snapshot) -> bool {
        let c = [end_of_lift.box_pose[0], end_of_lift.box_pose[1], end_of_lift.box_pose[2]];
        c[2] - start_z >= self.cfg.success_height && between(c, end_of_lift.pads, self.cfg.success_radius)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_split_the_script_in_four_equal_quarters() {
        let s = Script::new(&EvalConfig::default());
        let phases: Vec<Phase> = (0..500).map(|k| s.phase(k)).collect();
        for (q, p) in Phase::SCRIPTED.iter().enumerate() {
            assert!(phases[q * 125..(q + 1) * 125].iter().all(|x| x == p), "quarter {q} is not {p:?}");
        }
        assert!([Phase::Close, Phase::Lift, Phase::Carry].iter().all(|p| p.closed()) && !Phase::Home.closed());
    }

    #[test]
    fn targets_lift_carry_and_go_home_from_the_reached_pose() {
        let s = Script::new(&EvalConfig::default());
        let r = [0.4, -0.1, 0.12, 0.0, 1.0, 0.0, 0.0];
        assert_eq!(s.target(Phase::Close, r), r);
        assert_eq!(s.target(Phase::Lift, r), [0.4, -0.1, 0.12 + 0.3, 0.0, 1.0, 0.0, 0.0]);
        assert_eq!(s.target(Phase::Carry, [0.4, -0.1, 0.12, 0.0, 0.6, 0.8, 0.0]), [0.3, 0.0, 0.4, 0.0, 0.6, 0.8, 0.0]);
        assert_eq!(s.target(Phase::Home, r), [0.2, 0.0, 0.4, 0.0, 1.0, 0.0, 0.0]);
    }

    #[test]
    fn each_phase_ramps_its_target_from_the_last_one_then_holds_it() {
        let s = Script::new(&EvalConfig::default()); // 125 steps a phase, ramps of 100
        let r = [0.4, -0.1, 0.12, 0.0, 1.0, 0.0, 0.0];
        assert_eq!(s.target_at(0, r), r, "the close phase holds the reached pose");
        let z = |k: usize| s.target_at(k, r)[2];
        assert!((z(125) - (0.12 + 0.003)).abs() < 1e-6 && (z(174) - 0.27).abs() < 1e-6, "lift: {} {}", z(125), z(174));
        assert_eq!(s.target_at(224, r), s.target(Phase::Lift, r));
        assert_eq!(s.target_at(249, r), s.target(Phase::Lift, r));
        // home turns from the reached orientation to its own along the shorter arc, unit length
        let turned = [0.4, -0.1, 0.12, 0.0, -0.6, -0.8, 0.0];
        let q = s.target_at(375 + 49, turned);
        let norm: f32 = q[3..].iter().map(|x| x * x).sum();
        assert!((norm - 1.0).abs() < 1e-5 && q[4] > 0.0, "halfway home: {q:?}");
        assert_eq!(s.target_at(499, turned), s.target(Phase::Home, turned));
    }

    #[test]
    fn a_box_counts_as_lifted_only_high_enough_and_between_the_pads() {
        let s = Script::new(&EvalConfig::default());
        let at = |c: V3| Snapshot {
            hand: [0.0; 7],
            qpos: vec![0.0; 9],
            pads: [[0.4, 0.02, 0.3], [0.4, -0.02, 0.3]],
            box_pose: [c[0], c[1], c[2], 1.0, 0.0, 0.0, 0.0],
            keypoint_distance: 0.0,
        };
        assert!(s.lifted(0.025, &at([0.4, 0.0, 0.3])));
        // held off-centre: 4 cm along the box's long side is still between the pads
        assert!(s.lifted(0.025, &at([0.44, 0.005, 0.3])));
        // high enough but beside the fingers (outside the segment, or too far from it)
        assert!(!s.lifted(0.025, &at([0.4, 0.03, 0.3])));
        assert!(!s.lifted(0.025, &at([0.4, 0.0, 0.36])));
        // between the pads but not lifted far enough: 0.149 m up
        let low = Snapshot { pads: [[0.4, 0.02, 0.174], [0.4, -0.02, 0.174]], ..at([0.4, 0.0, 0.174]) };
        assert!(!s.lifted(0.025, &low));
        assert!(s.lifted(0.025, &Snapshot { pads: [[0.4, 0.02, 0.176], [0.4, -0.02, 0.176]], ..at([0.4, 0.0, 0.176]) }));
    }
}
