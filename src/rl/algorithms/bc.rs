//! Behaviour cloning (docs/recipe.md, stage 2): the student's losses (the teacher's action, the
//! box's pose), one update of Adam with global grad-norm clipping, the moving average of its weights,
//! and the DAgger rule that decides whose action each environment executes.

use super::optim::{adam, clip_grad_norm};
use crate::config::{BcConfig, Config};
use crate::rl::distributed::Ranks;
use crate::rl::networks::Student;
use crate::rl::networks::student::unit_rows;
use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};

/// The units of the pose loss's terms: each position axis's error is divided by `pos` (m), the
/// orientation term 1 - |<q_pred, q>| by `rot`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseScale {
    pub pos: [f32; 3],
    pub rot: f32,
}

impl PoseScale {
    /// Metres and the raw orientation term: the reference's loss.
    pub const METRES: Self = Self { pos: [1.0; 3], rot: 1.0 };
    /// The smallest spread a position axis is scaled by (m), and a yaw (rad): the reset's z is fixed.
    pub const MIN_POS: f32 = 0.01;
    pub const MIN_YAW: f32 = 0.01;

    /// [bc] pose_scaled: the spread (standard deviation) of the reset's box placement along each
    /// axis, (hi - lo) / sqrt(12) of a uniform range, at least `MIN_POS`; and the orientation term
    /// at a yaw error of one spread of the reset's yaw, 1 - cos(sigma / 2). An error of one spread
    /// costs 1 on every term, so the loss weighs centimetres where the box lies (the default's x:
    /// 11.5 cm, 1 cm costing 75 times its square in metres). Otherwise `METRES`.
    pub fn new(cfg: &Config) -> Self {
        if !cfg.bc.pose_scaled {
            return Self::METRES;
        }
        let t = &cfg.task;
        let spread = |[lo, hi]: [f32; 2], min: f32| ((hi - lo).abs() / 12f32.sqrt()).max(min);
        let yaw = spread(t.box_yaw, Self::MIN_YAW);
        Self { pos: [spread(t.box_x, Self::MIN_POS), spread(t.box_y, Self::MIN_POS), Self::MIN_POS], rot: 1.0 - (yaw / 2.0).cos() }
    }
}

/// The pose head's loss: the mean squared position error per axis, in units of `scale.pos`, plus
/// mean(1 - |<q_pred, q>|) of the normalised quaternions (the sign of a quaternion does not
/// matter) in units of `scale.rot`.
pub fn pose_loss(pred: Tensor<2>, target: Tensor<2>, scale: PoseScale) -> Tensor<1> {
    let unit = Tensor::<2>::from_data(TensorData::new(scale.pos.map(|s| 1.0 / s).to_vec(), [1, 3]), &pred.device());
    let pos = ((pred.clone().narrow(1, 0, 3) - target.clone().narrow(1, 0, 3)) * unit).square().mean();
    let q = unit_rows(pred.narrow(1, 3, 4));
    let dot = (q * target.narrow(1, 3, 4)).sum_dim(1).abs();
    pos + (dot.neg() + 1.0).mean() / scale.rot
}

/// The DAgger fallback: per environment, the student's action where it is within `threshold` of the
/// teacher's, else the teacher's. Returns the executed actions (n, 6), 1.0 where the student's ran,
/// and the squared distance between the two actions (n).
pub fn dagger(student: Tensor<2>, teacher: Tensor<2>, threshold: f32) -> (Tensor<2>, Tensor<1>, Tensor<1>) {
    let sq = (student.clone() - teacher.clone()).square().sum_dim(1); // (n, 1)
    let near = sq.clone().sqrt().lower_elem(threshold);
    let used = near.clone().float().squeeze_dim::<1>(1);
    (teacher.mask_where(near.expand(student.dims()), student), used, sq.squeeze_dim::<1>(1))
}

/// How close the hand's origin must be to the box's centre (m) for a step to count as the last reach:
/// at a grasp they are about 0.1 m apart (the hand's origin to its fingertips, 0.1034 m).
pub const NEAR_BOX: f32 = 0.2;

/// (n): 1 where the hand (n, 7) is within `NEAR_BOX` of the box (n, 7), else 0 (positions first).
pub fn hand_near_box(hand: Tensor<2>, box_pose: Tensor<2>) -> Tensor<1> {
    let d = (hand.narrow(1, 0, 3) - box_pose.narrow(1, 0, 3)).square().sum_dim(1);
    d.lower_elem(NEAR_BOX * NEAR_BOX).float().squeeze_dim::<1>(1)
}

/// Losses of one update (means over the batch), and with `Bc::profile` the seconds its forward
/// pass and losses took (the rest is the backward pass, the clip and Adam).
#[derive(Debug, Clone, Copy)]
pub struct BcStats {
    pub action_loss: f32,
    pub pose_loss: f32,
    pub forward_s: Option<f64>,
}

/// An exponential moving average of a student's float tensors, its weights and its BatchNorm running
/// statistics, off the autodiff graph. After update k (from 0) avg = d avg + (1 - d) trained, with
/// d = min(decay, (1 + k) / (10 + k)), so that the first updates do not average in the random start.
/// The two students are matched tensor by tensor in visiting order (one architecture), not by
/// parameter id, which a checkpoint loaded into a fresh student need not keep.
pub struct Ema {
    pub decay: f64,
    pub updates: usize,
    /// On the networks' device, without autodiff.
    pub model: Student,
}

impl Ema {
    /// Starts at `trained`'s tensors.
    pub fn new(trained: &Student, decay: f64) -> Self {
        Self { decay, updates: 0, model: trained.valid() }
    }

    pub fn update(&mut self, trained: &Student) {
        struct Flat(Vec<Tensor<1>>);
        impl ModuleVisitor for Flat {
            fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
                let n = p.shape().num_elements();
                self.0.push(p.val().reshape([n]));
            }
        }
        struct Blend {
            trained: std::vec::IntoIter<Tensor<1>>,
            d: f32,
        }
        impl ModuleMapper for Blend {
            fn map_float<const D: usize>(&mut self, p: Param<Tensor<D>>) -> Param<Tensor<D>> {
                let new = self.trained.next().expect("the averaged and the trained student have one architecture");
                p.map(|avg| {
                    let shape = avg.shape();
                    (avg.mul_scalar(self.d) + new.reshape(shape).mul_scalar(1.0 - self.d)).detach()
                })
            }
        }
        // valid() first: it folds the last BatchNorm update into the running statistics
        let mut flat = Flat(Vec::new());
        trained.valid().visit(&mut flat);
        let k = self.updates as f64;
        let d = self.decay.min((1.0 + k) / (10.0 + k)) as f32;
        self.model = self.model.clone().map(&mut Blend { trained: flat.0.into_iter(), d });
        self.updates += 1;
    }
}

/// The student, its optimizer and, with [bc] ema_decay > 0, the moving average of its weights.
pub struct Bc {
    pub cfg: BcConfig,
    pub pose_scale: PoseScale,
    /// On the autodiff variant of `device`: the weights Adam trains.
    pub model: Student,
    pub opt: ModuleOptimizer,
    pub ema: Option<Ema>,
    pub device: Device,
    /// Wait for the device after the forward pass and time it (`bench bc`; costs a sync).
    pub profile: bool,
    /// The ranks this update is shared with (docs/distributed.md): one by default.
    pub ranks: Ranks,
}

impl Bc {
    /// The student of `cfg.bc`, its pose loss scaled for `cfg.task`'s placements (`PoseScale::new`).
    pub fn new(cfg: &Config, device: &Device) -> Self {
        let b = &cfg.bc;
        let model = Student::new(b, &device.clone().autodiff());
        let ema = (b.ema_decay > 0.0).then(|| Ema::new(&model, b.ema_decay));
        Self {
            cfg: b.clone(),
            pose_scale: PoseScale::new(cfg),
            model,
            opt: adam().init(),
            ema,
            device: device.clone(),
            profile: false,
            ranks: Ranks::default(),
        }
    }

    /// The student that acts and is saved for evaluation (inference mode, on `device`): the moving
    /// average where there is one, else the trained weights.
    pub fn policy(&self) -> Student {
        match &self.ema {
            Some(ema) => ema.model.clone(),
            None => self.model.valid(),
        }
    }

    /// One Adam step on a mini-batch (tensors on `device`): loss = MSE(action, teacher's) + pose_weight
    /// x the pose loss of each estimate, the gradients clipped to `max_grad_norm` before the step.
    pub fn update(&mut self, images: Tensor<4>, hand: Tensor<2>, box_pose: Tensor<2>, teacher: Tensor<2>) -> anyhow::Result<BcStats> {
        let t0 = std::time::Instant::now();
        let (action_loss, pose) = self.losses(images, hand, box_pose, teacher);
        let loss = action_loss.clone() + pose.clone() * self.cfg.pose_weight;
        let forward_s = match self.profile {
            true => {
                self.device.sync().map_err(|e| anyhow::anyhow!("the networks' device failed: {e:?}"))?;
                Some(t0.elapsed().as_secs_f64())
            }
            false => None,
        };
        let grads = self.ranks.mean_gradients(&self.model, GradientsParams::from_grads(loss.backward(), &self.model));
        let grads = clip_grad_norm(&self.model, grads, self.cfg.max_grad_norm);
        self.model = self.opt.step(self.cfg.learning_rate, self.model.clone(), grads);
        if self.ranks.size() > 1 {
            // Each rank's BatchNorm saw its own batch: their running statistics averaged keep the
            // ranks' students the same (valid() first folds the forward's update into them).
            let _ = self.model.valid();
            self.model = self.ranks.mean_running_stats(self.model.clone());
        }
        if let Some(ema) = &mut self.ema {
            ema.update(&self.model);
        }
        // a device that fails (lavapipe runs out of buffer room on large mini-batches) is an error, not a panic
        let read = |t: Tensor<1>| {
            t.detach()
                .without_autodiff()
                .try_into_scalar::<f32>()
                .map_err(|e| anyhow::anyhow!("the networks' device failed during the student's update: {e:?}"))
        };
        Ok(BcStats { action_loss: read(action_loss)?, pose_loss: read(pose)?, forward_s })
    }

    /// The action and the pose loss of a mini-batch (on `device`), with their autodiff graph.
    pub fn losses(&self, images: Tensor<4>, hand: Tensor<2>, box_pose: Tensor<2>, teacher: Tensor<2>) -> (Tensor<1>, Tensor<1>) {
        let ad = |t: Tensor<2>| t.autodiff();
        let out = self.model.forward(images.autodiff(), ad(hand));
        let action_loss = (out.action - ad(teacher)).square().mean();
        let target = ad(box_pose);
        let pose = out
            .pose
            .into_iter()
            .map(|p| pose_loss(p, target.clone(), self.pose_scale))
            .reduce(|a, b| a + b)
            .expect("one estimate at least");
        (action_loss, pose)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::storage::{Batch, Buffer};
    use crate::rl::testing::{bc_of, reference, t2, vals};
    use burn::tensor::{Distribution, TensorData};

    /// A small student without dropout or keypoints: 4 channels pooled to 4 x 4, so 64 features a
    /// view, fused to 16.
    fn small_student(pose_weight: f32, stereo_pose: bool) -> BcConfig {
        BcConfig {
            pose_weight,
            stereo_pose,
            keypoints: false,
            conv_channels: vec![4, 4],
            fusion: 16,
            action_hidden: vec![16],
            pose_hidden: vec![8],
            dropout: 0.0,
            ..BcConfig::default()
        }
    }

    /// How far (max |change|) one update on random data moves the pose head's outputs on a probe.
    fn pose_head_moved(cfg: &BcConfig) -> f32 {
        let dev = Device::flex().autodiff();
        let r = |shape: [usize; 2]| Tensor::<2>::random(shape, Distribution::Uniform(-1.0, 1.0), &dev);
        let mut bc = bc_of(cfg, &dev);
        let width = if cfg.stereo_pose { cfg.fusion } else { 64 };
        let probe = Tensor::<2>::random([3, width], Distribution::Normal(0.0, 1.0), &Device::flex());
        let before = vals(bc.model.valid().pose.forward(probe.clone()));
        bc.update(Tensor::random([4, 6, 64, 64], Distribution::Uniform(0.0, 1.0), &dev), r([4, 7]), r([4, 7]), r([4, 6])).unwrap();
        let after = vals(bc.model.valid().pose.forward(probe));
        before.iter().zip(&after).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max)
    }

    #[test]
    fn pose_weight_scales_the_pose_loss_and_zero_leaves_the_pose_head_untrained() {
        // the action loss alone has no path to the pose head: Adam leaves it where it was
        for stereo in [false, true] {
            assert_eq!(pose_head_moved(&small_student(0.0, stereo)), 0.0);
            assert!(pose_head_moved(&small_student(1.0, stereo)) > 1e-4);
        }
    }

    #[test]
    fn the_stereo_pose_loss_trains_the_fused_features_the_action_head_reads() {
        // the pose loss's gradient at the fusion layer's weights: there with the stereo head, none
        // with a pose head a view, which reads the features before the fusion
        let fusion_grad = |stereo: bool| {
            let dev = Device::flex().autodiff();
            let bc = bc_of(&small_student(1.0, stereo), &dev);
            let r = |shape: [usize; 2]| Tensor::<2>::random(shape, Distribution::Uniform(-1.0, 1.0), &dev);
            let (_, pose) =
                bc.losses(Tensor::random([4, 6, 64, 64], Distribution::Uniform(0.0, 1.0), &dev), r([4, 7]), r([4, 7]), r([4, 6]));
            let grads = pose.backward();
            bc.model.fusion.weight.grad(&grads).map_or(0.0, |g| vals(g.abs().max()).into_iter().fold(0f32, f32::max))
        };
        assert!(fusion_grad(true) > 1e-6, "the stereo pose loss reaches the fusion layer");
        assert_eq!(fusion_grad(false), 0.0, "a pose head a view does not");
    }

    #[test]
    fn pose_loss_is_zero_at_the_target_whatever_the_quaternions_sign_or_norm() {
        let target = t2(&[0.4, 0.1, 0.03, 0.0, 1.0, 0.0, 0.0], [1, 7]);
        let flipped = t2(&[0.4, 0.1, 0.03, 0.0, -2.0, 0.0, 0.0], [1, 7]);
        assert!(vals(pose_loss(flipped, target.clone(), PoseScale::METRES))[0].abs() < 1e-6);
        // 0.1 m off in x and a quarter turn about z: 0.01 / 3 + 1 - cos(pi / 4)
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let off = t2(&[0.5, 0.1, 0.03, 0.0, h, h, 0.0], [1, 7]);
        let want = 0.01 / 3.0 + 1.0 - std::f32::consts::FRAC_1_SQRT_2;
        assert!((vals(pose_loss(off, target, PoseScale::METRES))[0] - want).abs() < 1e-5);
    }

    #[test]
    fn the_pose_scale_is_the_placements_spread_per_axis() {
        // the default placements: x in [0.2, 0.6], y in [-0.25, 0.25], z fixed, yaw in [-pi/4, pi/4]
        let mut scaled = Config::default();
        scaled.bc.pose_scaled = true;
        let s = PoseScale::new(&scaled);
        let want_pos = [0.4 / 12f32.sqrt(), 0.5 / 12f32.sqrt(), 0.01]; // 0.11547, 0.14434, the floor
        let yaw = std::f32::consts::FRAC_PI_2 / 12f32.sqrt(); // 0.45345 rad
        let want_rot = 1.0 - (yaw / 2.0).cos(); // 0.0255922
        assert!(s.pos.iter().zip(want_pos).all(|(a, b)| (a - b).abs() < 1e-6) && (s.rot - want_rot).abs() < 1e-6, "{s:?}");
        assert!((s.pos[0] - 0.115470).abs() < 1e-6 && (s.rot - 0.0255922).abs() < 1e-6);
        assert_eq!(PoseScale::new(&Config::default()), PoseScale::METRES, "the default, as the reference, in metres");
        // 2 cm off in x and 1 cm in y, turned by one spread of yaw: (0.02 / 0.11547)^2 / 3 +
        // (0.01 / 0.14434)^2 / 3 + 1 = 0.01000 + 0.00160 + 1
        let target = t2(&[0.4, 0.1, 0.025, 0.0, 1.0, 0.0, 0.0], [1, 7]);
        let (c, sn) = ((yaw / 2.0).cos(), (yaw / 2.0).sin());
        // (0, 1, 0, 0) turned about world z by yaw: (0, c, s, 0)
        let off = t2(&[0.42, 0.11, 0.025, 0.0, c, sn, 0.0], [1, 7]);
        let got = vals(pose_loss(off, target, s))[0];
        assert!((got - 1.0116).abs() < 1e-4, "{got}");
    }

    #[test]
    fn dagger_executes_the_students_action_only_near_the_teachers() {
        let teacher = t2(&[0.0; 12], [2, 6]);
        // env 0 is 0.5 from the teacher, env 1 is 1.5 away
        let student = t2(&[0.3, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.9, 1.2, 0.0, 0.0], [2, 6]);
        let (act, used, sq) = dagger(student, teacher, 1.0);
        assert_eq!(vals(used), vec![1.0, 0.0]);
        assert!(vals(sq).iter().zip([0.25, 2.25]).all(|(a, b)| (a - b).abs() < 1e-6));
        assert_eq!(vals(act), vec![0.3, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    }

    #[test]
    fn near_box_counts_the_hands_within_near_box_of_the_box() {
        // the box at (0.5, 0, 0.03); hands 0.15 m above it, 0.25 m to its side, and 0.19 m off in 3d
        let box_pose = t2(&[0.5, 0.0, 0.03, 1.0, 0.0, 0.0, 0.0].repeat(3), [3, 7]);
        let hand =
            t2(&[0.5, 0.0, 0.18, 0.0, 1.0, 0.0, 0.0, 0.75, 0.0, 0.03, 0.0, 1.0, 0.0, 0.0, 0.61, 0.11, 0.13, 0.0, 1.0, 0.0, 0.0], [3, 7]);
        // the third: (0.11, 0.11, 0.10) is 0.185 m
        assert_eq!(vals(hand_near_box(hand, box_pose)), vec![1.0, 0.0, 1.0]);
    }

    /// A small student's fusion weights and first running mean, as numbers.
    fn watched(s: &Student) -> Vec<f32> {
        let mut v = vals(s.fusion.weight.val());
        v.extend(vals(s.encoder.norms[0].running_mean.value()));
        v
    }

    #[test]
    fn the_moving_average_follows_the_trained_weights_and_batch_statistics() {
        let dev = Device::flex();
        dev.seed(5);
        let cfg = BcConfig {
            conv_channels: vec![4, 4],
            fusion: 16,
            action_hidden: vec![16],
            pose_hidden: vec![8],
            ema_decay: 0.5,
            ..BcConfig::default()
        };
        let mut bc = bc_of(&cfg, &dev);
        let r = |shape: [usize; 2]| Tensor::<2>::random(shape, Distribution::Uniform(-1.0, 1.0), &dev);
        let mut avg = watched(&bc.model.valid());
        for k in 0..3 {
            bc.update(Tensor::random([4, 6, 64, 64], Distribution::Uniform(0.0, 1.0), &dev), r([4, 7]), r([4, 7]), r([4, 6])).unwrap();
            // d = min(0.5, (1 + k) / (10 + k)): 0.1, 0.18, 0.25
            let d = (0.5f32).min((1.0 + k as f32) / (10.0 + k as f32));
            let trained = watched(&bc.model.valid());
            avg = avg.iter().zip(&trained).map(|(a, t)| d * a + (1.0 - d) * t).collect();
            let got = watched(&bc.policy());
            assert!(trained.iter().zip(&got).any(|(t, g)| (t - g).abs() > 1e-4), "update {k}: the average is not just the trained weights");
            for (i, (g, w)) in got.iter().zip(&avg).enumerate() {
                assert!((g - w).abs() < 1e-5 * (1.0 + w.abs()), "update {k}, value {i}: {g} vs {w}");
            }
        }
        assert_eq!(bc.ema.as_ref().unwrap().updates, 3);
    }

    #[test]
    fn the_student_learns_a_handful_of_buffered_steps() {
        // The stereo head with the scaled pose loss (7 at the start, against an action loss of 0.3)
        // holds the shared features on the pose first: its action loss falls after ~30 updates.
        let stereo = BcConfig { stereo_pose: true, pose_scaled: true, ..BcConfig::default() };
        for (name, b) in [("the reference", reference()), ("the default", BcConfig::default()), ("the stereo head", stereo)] {
            learns(name, &b);
        }
    }

    fn learns(name: &str, b: &BcConfig) {
        let dev = Device::flex();
        dev.seed(3);
        let mut bc = bc_of(b, &dev);
        // two steps of 4 environments, buffered, then learned from; the boxes where resets put them
        // (the scaled pose loss weighs a metre outside them ten thousand times)
        let mut buf = Buffer::new(100, [6, 64, 64], &dev);
        let row = |v: [f32; 7]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [1, 7]), &dev);
        let (lo, span) = (row([0.2, -0.25, 0.025, -1.0, -1.0, -1.0, -1.0]), row([0.4, 0.5, 0.0, 2.0, 2.0, 2.0, 2.0]));
        for _ in 0..2 {
            let r = |shape: [usize; 2], lo: f32| Tensor::<2>::random(shape, Distribution::Uniform(lo as f64, 1.0), &dev);
            let box_pose = r([4, 7], 0.0) * span.clone() + lo.clone();
            buf.push(Batch {
                images: Tensor::random([4, 6, 64, 64], Distribution::Uniform(0.0, 1.0), &dev),
                hand: r([4, 7], -1.0),
                box_pose,
                teacher: r([4, 6], -1.0),
            });
        }
        let all = Tensor::from_data(TensorData::new((0..8i64).collect::<Vec<_>>(), [8]), &dev);
        let losses: Vec<f32> = (0..100)
            .map(|_| {
                let b = buf.batch(all.clone());
                bc.update(b.images, b.hand, b.box_pose, b.teacher).unwrap().action_loss
            })
            .collect();
        println!("{name}: action loss over 100 updates: {losses:.3?}");
        assert!(losses[99] < 0.2 * losses[0], "{name}: the action loss went from {} to {}", losses[0], losses[99]);
    }
}
