//! The evaluated policy: the teacher's actor on the privileged observations, or the student on
//! what its cameras see, with --teacher acting on the student's estimate of the box.

use super::inputs::Inputs;
use crate::config::{Config, InputError};
use crate::rl::env::VecEnv;
use crate::rl::networks::Mlp;
use crate::rl::networks::Student;
use crate::rl::networks::student::unit_rows;
use crate::rl::runners::distill;
use crate::rl::{Stage, checkpoint};
use crate::task::grasp::{GraspEnv, with_box};
use crate::task::stereo::Cameras;
use anyhow::Result;
use burn::tensor::{Device, Tensor};
use std::path::Path;

/// The evaluated policy: the teacher's actor on the privileged observations, or the student on
/// what its cameras see.
// One policy an evaluation, never stored in bulk: its size does not matter.
#[allow(clippy::large_enum_variant)]
pub enum Policy {
    Teacher(Mlp),
    /// The student, its cameras, which weights act: "average" or "trained" (eval.json's `weights`),
    /// and with --teacher the teacher that acts on the box the student sees.
    Student(Student, Cameras, &'static str, Option<Control>),
}

/// --teacher: the teacher's actor, acting on the student's box estimate smoothed over the episode.
pub struct Control {
    actor: Mlp,
    /// The smoothed estimate (n, 7); None before the episode's first step.
    seen: Option<Tensor<2>>,
}

/// Each step's estimate enters the smoothed one with weight 1 - SMOOTHING (a time constant of 10
/// control steps, 0.1 s). On one student (pw30, checkpoint 110, `-B 100 --seed 1`) the teacher
/// lifted 77 boxes on the raw estimates and 86 on these (88 on the first frame's alone, which
/// cannot follow a box that moves).
const SMOOTHING: f32 = 0.9;

impl Control {
    /// The estimate to act on after this step's `seen` (n, 7): positions and (same-hemisphere)
    /// quaternions averaged, the quaternion normalised.
    fn smooth(&mut self, seen: Tensor<2>) -> Tensor<2> {
        let s = match self.seen.take() {
            None => seen,
            Some(prev) => {
                let avg = prev * SMOOTHING + seen * (1.0 - SMOOTHING);
                Tensor::cat(vec![avg.clone().narrow(1, 0, 3), unit_rows(avg.narrow(1, 3, 4))], 1)
            }
        };
        self.seen = Some(s.clone());
        s
    }

    fn restart(&mut self) {
        self.seen = None;
    }
}

impl Policy {
    pub fn load(inp: &Inputs, stage: Stage, env: &GraspEnv, dev: &Device) -> Result<Self> {
        let cfg = &inp.cfg;
        match stage {
            Stage::Rl => Ok(Policy::Teacher(
                checkpoint::load_teacher(&inp.checkpoint, &cfg.ppo, env.obs_groups()[0].1, env.num_actions(), dev)?.actor,
            )),
            Stage::Bc => {
                let cams = Cameras::new(env, cfg)?;
                let (student, which) = load_student(&inp.checkpoint, cfg, cams.image_shape(), inp.trained_weights, dev)?;
                Ok(Policy::Student(student, cams, which, None))
            }
        }
    }

    /// The deterministic action (the teacher's mean; the student in inference mode) for the state
    /// `obs` describes; for the student also where its pose head places the box (n, 7: its
    /// estimate, `StudentOut::box_estimate`) and how far that is from where the box is (n, m).
    pub fn act(&mut self, env: &GraspEnv, obs: Tensor<2>, dev: &Device) -> (Tensor<2>, Option<(Tensor<2>, Tensor<1>)>) {
        match self {
            Policy::Teacher(actor) => (actor.forward(obs.to_device(dev)), None),
            Policy::Student(student, cams, _, control) => {
                let v = cams.vision(env);
                let out = student.forward(v.images.to_device(dev), v.hand.to_device(dev));
                let seen = out.box_estimate();
                let off = seen.clone().narrow(1, 0, 3) - v.box_pose.to_device(dev).narrow(1, 0, 3);
                let action = match control {
                    Some(c) => {
                        let seen = c.smooth(seen.clone());
                        c.actor.forward(with_box(obs.to_device(dev), seen))
                    }
                    None => out.action,
                };
                (action, Some((seen, off.square().sum_dim(1).sqrt().squeeze_dim::<1>(1))))
            }
        }
    }

    /// --teacher: this teacher acts on the box the student sees.
    pub fn controlled_by(self, teacher: &Path, base: &Config, logs: &Path, env: &GraspEnv, dev: &Device) -> Result<Self> {
        let Policy::Student(student, cams, which, _) = self else { anyhow::bail!("--teacher acts on a student's perception (--stage bc)") };
        let (path, ppo) = checkpoint::find_teacher(base, Some(teacher), logs)?;
        let actor = checkpoint::load_teacher(&path, &ppo, env.obs_groups()[0].1, env.num_actions(), dev).map_err(InputError::wrap)?.actor;
        Ok(Policy::Student(student, cams, which, Some(Control { actor, seen: None })))
    }

    /// A new episode: nothing seen yet.
    pub fn restart(&mut self) {
        if let Policy::Student(.., Some(c)) = self {
            c.restart();
        }
    }
}

/// A student checkpoint's weights for images of `image` (channels, height, width): the moving
/// average where it holds one (unless `trained_weights`), and which they are ("average" or
/// "trained", eval.json's `weights`).
pub fn load_student(
    checkpoint: &Path,
    cfg: &Config,
    image: [usize; 3],
    trained_weights: bool,
    dev: &Device,
) -> Result<(Student, &'static str)> {
    let b = distill::read(checkpoint, &cfg.bc, image)?;
    // the model block is what acts: the weights' moving average where the fourth block holds the trained ones
    let (weights, which) = match (trained_weights, b.trained) {
        (false, Some(_)) => (b.model, "average"),
        (false, None) => (b.model, "trained"),
        (true, Some(trained)) => (trained, "trained"),
        (true, None) => anyhow::bail!(
            "{}: --trained-weights, but this student holds one set of weights (trained without [bc] ema_decay)",
            checkpoint.display()
        ),
    };
    Ok((checkpoint::load_record(checkpoint, Student::new(&cfg.bc, dev), weights)?, which))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::TensorData;

    #[test]
    fn control_smooths_the_estimates_over_an_episode_and_restarts_with_it() {
        let dev = Device::flex();
        let pose = |v: [f32; 7]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [1, 7]), &dev);
        let close = |t: Tensor<2>, b: &[f32]| {
            let a = t.into_data().try_to_vec::<f32>().unwrap();
            assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6), "{a:?} != {b:?}");
        };
        let mut c = Control { actor: Mlp::new(14, &[4], 6, &dev), seen: None };
        let (a, b) = ([0.4, 0.1, 0.03, 0.0, 1.0, 0.0, 0.0], [0.5, 0.0, 0.05, 0.0, 0.0, 1.0, 0.0]);
        // the first estimate as it is, then 0.9 of the last plus 0.1 of the new, the quaternion of unit length
        close(c.smooth(pose(a)), &a);
        let n = 0.82f32.sqrt();
        close(c.smooth(pose(b)), &[0.41, 0.09, 0.032, 0.0, 0.9 / n, 0.1 / n, 0.0]);
        // a new episode forgets the last one
        c.restart();
        close(c.smooth(pose(b)), &b);
    }
}
